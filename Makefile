# The two commands of the README: `make demo` and `make test`. Both build .venv from nothing.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl

.PHONY: demo test lint lock clean

$(VENV)/.installed: pyproject.toml requirements.lock
	@bash .ci/system-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -c "import pinocchio, placo, osqp, daqp, proxsuite, mujoco, viser, PIL, playwright; print('qp_gaze: dependencies import cleanly')"
	@touch $@

# The browser demo on http://127.0.0.1:8080 (Ctrl-C stops). Options: make demo ARGS="--port 8081
# --tasks tasks/nodding.yaml" (--host other than 127.0.0.1 exposes it to the network).
demo: $(VENV)/.installed
	$(PY) web/app.py $(ARGS)

test: $(VENV)/.installed
	$(VENV)/bin/ruff check qp_gaze tests robots web
	$(PY) -m pytest -q

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check qp_gaze tests robots web

# Re-resolve the pinned set in a throw-away venv (needs the registries).
lock:
	rm -rf /tmp/qp_gaze_lock && $(PYTHON) -m venv /tmp/qp_gaze_lock
	/tmp/qp_gaze_lock/bin/pip install --quiet -e ".[dev]"
	/tmp/qp_gaze_lock/bin/pip freeze --exclude-editable > requirements.lock

clean:
	rm -rf $(VENV) out
