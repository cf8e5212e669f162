"""The compiled OSQP path (qp_gaze/kernels/osqp_c.py) refuses what it cannot check — another
layout, version or build, a surprise in detection — and the controller then runs on osqp's
Python interface, with the reason logged; its views raise after close, and solve_tick refuses
arrays that do not fit the solver.

Layout changes are simulated on our side of the interface (the library cannot be rebuilt
here): a layout that lacks the library's last field is what a field added at the end of the
library's struct looks like to us.
"""

from __future__ import annotations

import ctypes
import logging
import types

import numpy as np
import pytest

from qp_gaze.kernels import osqp_c
from tests.conftest import KINEMATIC, make_system

FIELDS = list(osqp_c.Settings._fields_)
NAMES = [name for name, _ in FIELDS]


@pytest.fixture(autouse=True)
def _fresh_detection():
    osqp_c.available.cache_clear()
    yield
    osqp_c.available.cache_clear()


def _layout(fields):
    class Settings(ctypes.Structure):
        _fields_ = fields

    return Settings


def _swapped(a: str, b: str):
    f = FIELDS.copy()
    i, j = NAMES.index(a), NAMES.index(b)
    f[i], f[j] = (b, f[j][1]), (a, f[i][1])
    return f


def _refused(monkeypatch, fields=None) -> str:
    if fields is not None:
        monkeypatch.setattr(osqp_c, "Settings", _layout(fields))
    ok, why = osqp_c.detect()
    assert not ok and why
    return why


def test_the_pinned_osqp_is_accepted():
    assert osqp_c.detect() == (True, "")


def test_a_field_added_at_the_end_of_the_librarys_struct_is_refused(monkeypatch):
    why = _refused(monkeypatch, FIELDS[:-1])
    assert "lacks" in why and "polish_refine_iter" in why, why


def test_a_field_only_our_layout_has_is_refused(monkeypatch):
    why = _refused(monkeypatch, [*FIELDS, ("new_field", ctypes.c_int)])
    assert "new_field" in why, why


@pytest.mark.parametrize(("a", "b"), [("allocate_solution", "verbose"), ("eps_abs", "eps_rel")])
def test_two_fields_with_equal_defaults_swapped_are_refused(monkeypatch, a, b):
    """Both default to the same value (1; 1e-3), so the defaults check cannot tell; the
    cross-check solve with other values can (a NULL solution; other iterations)."""
    monkeypatch.setattr(osqp_c, "Settings", _layout(_swapped(a, b)))
    assert osqp_c._check_settings_layout() == ""
    why = _refused(monkeypatch)
    assert ("NULL" in why) if a == "allocate_solution" else ("iter" in why), why


def test_another_osqp_version_or_build_is_refused(monkeypatch):
    monkeypatch.setattr(osqp_c, "_version", lambda: b"1.0.1")
    assert "1.0.1" in _refused(monkeypatch)
    monkeypatch.undo()
    monkeypatch.setattr(osqp_c._ext, "OSQP_USE_LONG", 1)
    assert "OSQP_USE_LONG=ON" in _refused(monkeypatch)
    monkeypatch.undo()
    monkeypatch.setattr(osqp_c._ext, "OSQP_USE_FLOAT", 1)
    assert "OSQP_USE_FLOAT=ON" in _refused(monkeypatch)


class _Renamed(types.ModuleType):
    """osqp's extension module as a later osqp might have it: one attribute renamed (osqp's
    own interface, released with it, would use the new name; our detection reads the old)."""

    def __init__(self, real, gone: str) -> None:
        super().__init__(real.__name__)
        self._real, self._gone = real, gone

    def __getattr__(self, name: str):
        if name == self._gone:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        return getattr(self._real, name)


@pytest.mark.parametrize("gone", ["OSQP_USE_FLOAT", "OSQPSettings", "osqp_set_default_settings"])
def test_a_renamed_attribute_falls_back_to_the_python_interface_with_a_logged_reason(
        monkeypatch, caplog, gone):
    monkeypatch.setattr(osqp_c, "_ext", _Renamed(osqp_c._ext, gone))
    assert "AttributeError" in _refused(monkeypatch) and gone in osqp_c.detect()[1]
    with caplog.at_level(logging.WARNING, logger="qp_gaze.kernels.osqp_c"):
        s = make_system(overrides=list(KINEMATIC), mode="qp")  # the default configuration
    assert s.controller._osqp_c is None
    assert "compiled path is off" in caplog.text and "AttributeError" in caplog.text
    res = s.controller.step(s.q0.copy(), np.array([1.0, 0.1, 1.6]), np.zeros(3), 0.0)
    assert res.ok and np.all(np.isfinite(res.qdot))


def test_views_raise_after_close_and_the_controller_holds():
    c = osqp_c.OsqpC(3, eps_abs=1e-7, verbose=False)
    assert c.x.shape == (3,)
    c.close()
    for view in ("x", "info", "status_val", "iterations"):
        with pytest.raises(RuntimeError, match="closed"):
            getattr(c, view)
    s = make_system(overrides=list(KINEMATIC), mode="qp")
    ctrl = s.controller
    args = (s.q0.copy(), np.array([1.0, 0.1, 1.6]), np.zeros(3), 0.0)
    assert ctrl.step(*args).ok  # binds the solver's views into the compiled tick
    ctrl._osqp_c.close()
    res = ctrl.step(*args)
    assert res.status.startswith("fallback: RuntimeError") and "closed" in res.status
    assert np.all(res.qdot == 0)


def test_solve_tick_refuses_arrays_that_do_not_fit_the_solver():
    n = 4
    c = osqp_c.OsqpC(n, eps_abs=1e-7, verbose=False)
    H, g = np.eye(n), np.ones(n)
    bounds, px = np.array([-np.ones(n), np.ones(n)]), np.empty(n * (n + 1) // 2)
    assert osqp_c.solve_tick(c.solver, c.n, H, g, bounds, px, px.size) == 0
    solved = c.iterations
    bad = {
        "short g": (H[:3, :3], g[:3], bounds[:, :3], px[:6], 6),
        "H not n × n": (H[:3], g, bounds, px, px.size),
        "bounds not 2 × n": (H, g, bounds[:1], px, px.size),
        "px too short": (H, g, bounds, px[:-1], px.size),
        "nnz_p not n(n+1)/2": (H, g, bounds, px, px.size + 1),
        "g not contiguous": (H, np.ones(2 * n)[::2], bounds, px, px.size),
        "bounds not contiguous": (H, g, np.ones((2, 2 * n))[:, ::2], px, px.size),
    }
    for what, (H_, g_, b_, px_, nnz) in bad.items():
        assert osqp_c.solve_tick(c.solver, c.n, H_, g_, b_, px_, nnz) == osqp_c.BAD_INPUT, what
    assert c.iterations == solved  # OSQP was not called
    c.close()


def test_only_fields_the_check_verified_are_written_by_name():
    with pytest.raises(ValueError, match="not OSQP settings: eps_absolute"):
        osqp_c.OsqpC(3, eps_absolute=1e-7)
    with pytest.raises(ValueError, match="does not verify: delta"):
        osqp_c.OsqpC(3, delta=1e-5)


def test_two_fields_it_never_writes_may_be_swapped(monkeypatch):
    """eps_prim_inf and eps_dual_inf (both 1e-4) are never written: the library keeps its
    own defaults in its own struct, wherever our layout thinks they are."""
    monkeypatch.setattr(osqp_c, "Settings", _layout(_swapped("eps_prim_inf", "eps_dual_inf")))
    assert osqp_c.detect() == (True, "")
