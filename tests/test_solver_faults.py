"""Injected solver faults: the qp controller sends a safe command, counts it, and recovers."""

from __future__ import annotations

import numpy as np
import osqp
import pytest

from qp_gaze.controllers.backends import CAPPED
from qp_gaze.errors import NoSolutionFound
from qp_gaze.loop import Loop
from tests.conftest import KINEMATIC, TASKS, make_system


def _run(system, ticks):
    loop = Loop(system)
    for _ in range(ticks):
        loop.tick()
    return loop


def _check_safe(loop):
    m = loop.s.model
    q = np.asarray(loop.log.q)
    qdot = np.asarray(loop.log.qdot)
    assert np.all(np.isfinite(qdot)) and np.all(np.isfinite(q))
    assert np.all(q >= m.lower - 1e-12) and np.all(q <= m.upper + 1e-12)
    assert np.all(np.abs(qdot) <= m.velocity_limit + 1e-12)
    assert loop.stats.sent_beyond_limits == 0


@pytest.mark.parametrize("priority", ["soft", "strict"])
def test_iteration_limit_one_falls_back_every_tick_and_stays_safe(priority):
    s = make_system(TASKS / "joint_limits.yaml", [*KINEMATIC, "controller.qp.max_iter=1",
                                                  f"controller.qp.priority={priority}"], "qp")
    loop = _run(s, 300)
    c = s.controller
    if priority == "soft":
        assert c.fallbacks > 250
        assert all(st.startswith(f"fallback: osqp found no solution: {CAPPED}")
                   for st in loop.log.status[1:])
    else:  # strict: a failed stage 2 sends the gaze-optimal stage-1 command instead
        assert c.fallbacks + c.stage2_skipped > 250 and c.stage2_skipped > 0
        assert all(st.startswith("fallback") and CAPPED in st for st in loop.log.status[1:])
    assert sum(loop.stats.fallback_reasons.values()) == loop.stats.fallbacks > 250
    _check_safe(loop)
    # The damped-pseudoinverse fallback still tracks, to what the gaze law itself gives: with
    # the target's feed-forward, the first-order law ẋ = ṙ + kp·(r − x) integrated at dt lags by
    # e = dt·|r̈|/(2·kp) — here r̈ ≤ A·(2πf)² = 0.39 m/s², so ≤ 0.2 mm, at ≥ 1.0 m from the
    # eye: ≤ 0.30 px through the narrow camera's fx (measured 0.16 px, the QP 0.18 px). (On
    # the way there, while the tightened limit clips the fallback, it is 27 px off, where the
    # QP redistributes to the other joints: 0.26 px.)
    sc, dt, kp = s.cfg.scenario, s.controller.dt, s.tasks.gaze.kp
    acc = max(sc.amplitude_m) * (2 * np.pi * sc.frequency_hz) ** 2
    bound_px = s.cfg.robot.cameras["left_narrow"].fx * dt * acc / (2 * kp) / 1.0
    assert bound_px < 0.35
    uv = loop.log.uv[-1][loop.log.cameras.index("left_narrow")]
    assert np.hypot(uv[0] - 320, uv[1] - 240) < bound_px


class _Flaky:
    """Wraps a backend: raises (an exception or a failed status) on chosen calls."""

    def __init__(self, backend, fail_on: set[int], exc: Exception):
        self.backend, self.fail_on, self.exc, self.calls = backend, fail_on, exc, 0
        self.iterations = 0

    def solve(self, *args, **kw):
        self.calls += 1
        if self.calls in self.fail_on:
            raise self.exc
        out = self.backend.solve(*args, **kw)
        self.iterations = self.backend.iterations
        return out


class _FlakyOsqpC:
    """Wraps the compiled OSQP tick: on chosen calls it raises, or reports OSQP's
    "maximum iterations reached" status (what the C solver says when it gives up)."""

    def __init__(self, tick, fail_on: set[int], exc: Exception | None):
        self.tick, self.fail_on, self.exc, self.calls = tick, fail_on, exc, 0

    def __call__(self, *args):
        self.calls += 1
        mask, flag, status, iters, finite = self.tick(*args)
        if self.calls in self.fail_on:
            if self.exc is not None:
                raise self.exc
            status = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
        return mask, flag, status, iters, finite


FAULTS = [RuntimeError("segfault-like failure in the solver"),
          NoSolutionFound("osqp", "primal infeasible"), ValueError("bad matrix")]
FAULT_IDS = ["exception", "infeasible", "bad-data"]


@pytest.mark.parametrize("exc", FAULTS, ids=FAULT_IDS)
def test_solver_fault_is_counted_logged_and_recovered_from(exc):
    """A backend called from Python (DAQP) that raises on ten ticks."""
    s = make_system(overrides=[*KINEMATIC, "run.duration_s=3", "controller.qp.solver=daqp"],
                    mode="qp")
    ctrl = s.controller
    ctrl._stage1 = _Flaky(ctrl._stage1, set(range(50, 60)), exc)
    loop = _run(s, 200)
    assert ctrl.fallbacks == 10
    statuses = loop.log.status
    assert all(st.startswith("fallback") for st in statuses[49:59])
    assert type(exc).__name__ in statuses[49] or "no solution" in statuses[49]
    assert all(st == "solved" for st in statuses[59:])  # recovered on the next good solve
    _check_safe(loop)


@pytest.mark.parametrize("exc", [None, *FAULTS], ids=["max-iter", *FAULT_IDS])
def test_compiled_osqp_fault_is_counted_logged_and_recovered_from(exc):
    """OSQP called from the compiled tick: a failed status or an exception on ten ticks."""
    s = make_system(overrides=[*KINEMATIC, "run.duration_s=3"], mode="qp")
    ctrl = s.controller
    assert ctrl._osqp_c is not None
    ctrl._tick.solve_osqp = _FlakyOsqpC(ctrl._tick.solve_osqp, set(range(50, 60)), exc)
    loop = _run(s, 200)
    assert ctrl.fallbacks == 10
    statuses = loop.log.status
    assert all(st.startswith("fallback") for st in statuses[49:59])
    if exc is None:
        assert statuses[49] == (f"fallback: osqp found no solution: {CAPPED} (4000 "
                                "iterations, n=9)")
    else:
        assert type(exc).__name__ in statuses[49] and "holding" in statuses[49]
    assert all(st == "solved" for st in statuses[59:])
    _check_safe(loop)


def test_infeasible_bounds_are_impossible_by_construction():
    """A joint pushed past its limit (e.g. by a disturbance) still gets lb ≤ ub: the bound pulls
    it back no faster than its speed limit."""
    s = make_system(overrides=list(KINEMATIC), mode="qp")
    m = s.model
    q = m.rest.copy()
    q[0] = m.upper[0] + 0.3  # far outside
    q[1] = m.lower[1] - 0.3
    lb, ub = s.controller.velocity_bounds(q)
    assert np.all(lb <= ub)
    res = s.controller.step(q, np.array([1.0, 0.0, 1.6]), np.zeros(3), 0.0)
    assert res.ok and res.qdot[0] < 0 and res.qdot[1] > 0
    assert np.all(res.qdot >= lb) and np.all(res.qdot <= ub)


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
@pytest.mark.parametrize("bad", ["q", "r", "rdot"])
def test_non_finite_input_holds_still(mode, bad):
    s = make_system(overrides=list(KINEMATIC), mode=mode)
    args = {"q": s.q0.copy(), "r": np.array([1.0, 0.1, 1.6]), "rdot": np.zeros(3)}
    args[bad] = args[bad].copy()
    args[bad][0] = np.nan
    res = s.controller.step(args["q"], args["r"], args["rdot"], 0.0)
    assert not res.ok and f"non-finite {bad}" in res.status
    assert np.all(res.qdot == 0)
