"""OSQP's C API called from compiled code: the soft tick's OSQP solve without Python in between.

The ``osqp`` wheel links OSQP 1.0's C library into its extension module and exports its API
(``osqp_setup``, ``osqp_update_data_vec``, ``osqp_update_data_mat``, ``osqp_solve``, ...). Through
pybind11 and the Python backend a solve costs ~12.5 µs; the C functions themselves ~9 µs (the
KKT refactorisation after the P update, then ~25 ADMM iterations) — `qp-gaze bench`, sections.
:class:`OsqpC` sets up its own solver through ctypes with the settings the ``osqp`` Python
interface would use (copied field by field from an ``osqp.OSQP`` set up with them), and
:func:`solve_tick` runs update + solve from numba.

Layouts: ``OSQPSettings`` is declared below as in OSQP 1.0.0's ``osqp_api_types.h``; the module
checks it against the library's own defaults (``OSQPSettings_new``) field by field, and
``OSQPInfo.status_val`` / ``iter`` against a solve through the pybind interface. If either check
fails (another OSQP build), :func:`available` says why and the controller keeps the pybind path.

Numba cannot cache functions that call ctypes functions (their addresses change per process),
so :func:`solve_tick` compiles once per process (~0.5 s) on first use.
"""

from __future__ import annotations

import ctypes
import functools
import weakref

import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

OSQP_SOLVED = 1  # OSQPInfo.status_val of a solved problem
# OSQPInt is int in the wheel (built with OSQP_USE_LONG OFF), OSQPFloat double
_P, _I, _D = ctypes.c_void_p, ctypes.c_int, ctypes.c_double


class Settings(ctypes.Structure):
    """``OSQPSettings`` of OSQP 1.0.0."""

    _fields_ = [
        ("device", _I), ("linsys_solver", _I), ("allocate_solution", _I), ("verbose", _I),
        ("profiler_level", _I), ("warm_starting", _I), ("scaling", _I), ("polishing", _I),
        ("rho", _D), ("rho_is_vec", _I), ("sigma", _D), ("alpha", _D),
        ("cg_max_iter", _I), ("cg_tol_reduction", _I), ("cg_tol_fraction", _D),
        ("cg_precond", _I), ("adaptive_rho", _I), ("adaptive_rho_interval", _I),
        ("adaptive_rho_fraction", _D), ("adaptive_rho_tolerance", _D), ("max_iter", _I),
        ("eps_abs", _D), ("eps_rel", _D), ("eps_prim_inf", _D), ("eps_dual_inf", _D),
        ("scaled_termination", _I), ("check_termination", _I), ("check_dualgap", _I),
        ("time_limit", _D), ("delta", _D), ("polish_refine_iter", _I),
    ]


# OSQPInfo of OSQP 1.0.0: char status[32]; int status_val; int status_polish; 5 doubles; int iter
INFO_STATUS_VAL, INFO_ITER = 32 // 4, (32 + 4 + 4 + 5 * 8) // 4  # indices as int32 words

_LOAD_ERROR = ""
try:
    from osqp import ext_builtin as _ext

    _lib = ctypes.CDLL(_ext.__file__)

    def _fn(name: str, restype, *argtypes):
        f = getattr(_lib, name)
        f.restype, f.argtypes = restype, list(argtypes)
        return f

    _csc_new = _fn("OSQPCscMatrix_new", _P, _I, _I, _I, _P, _P, _P)
    _csc_free = _fn("OSQPCscMatrix_free", None, _P)
    _settings_new = _fn("OSQPSettings_new", _P)
    _settings_free = _fn("OSQPSettings_free", None, _P)
    _setup = _fn("osqp_setup", _I, ctypes.POINTER(_P), _P, _P, _P, _P, _P, _I, _I, _P)
    _cleanup = _fn("osqp_cleanup", _I, _P)
    update_vec = _fn("osqp_update_data_vec", _I, _P, _P, _P, _P)
    update_mat = _fn("osqp_update_data_mat", _I, _P, _P, _P, _I, _P, _P, _I)
    solve = _fn("osqp_solve", _I, _P)
except (ImportError, OSError, AttributeError) as exc:  # another osqp build: keep pybind
    _LOAD_ERROR = f"OSQP's C API is not reachable: {exc}"


def _bound_settings(ext_settings) -> dict[str, float]:
    return {name: getattr(ext_settings, name) for name, _ in Settings._fields_
            if hasattr(ext_settings, name)}


def _check_settings_layout() -> str:
    """'' if our Settings reads the library's defaults as the pybind interface sees them."""
    p = _settings_new()
    try:
        ours = Settings.from_address(p)
        ref = _ext.OSQPSettings()
        _ext.osqp_set_default_settings(ref)
        for name, value in _bound_settings(ref).items():
            mine = getattr(ours, name)
            if (float(mine) if isinstance(mine, float) else int(mine)) != (
                    float(value) if isinstance(value, float) else int(value)):
                return f"OSQPSettings.{name} reads {mine}, the library's default is {value}"
        return ""
    finally:
        _settings_free(p)


class OsqpC:
    """OSQP set up once for min ½xᵀPx + qᵀx, lb ≤ x ≤ ub (A = I), dense upper-triangular P.

    ``settings``: the keyword arguments of ``osqp.OSQP.setup`` (eps_abs, max_iter, ...).
    """

    def __init__(self, n: int, check: bool = True, **settings) -> None:
        ok, why = available() if check else (True, "")
        if not ok:
            raise RuntimeError(why)
        self.n = n
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        A = sp.csc_matrix(np.eye(n))
        # The settings the Python interface would use: set one up and copy its fields over.
        py = osqp.OSQP()
        py.setup(P=P, q=np.zeros(n), A=A, l=-np.ones(n), u=np.ones(n), **settings)
        defaults = _settings_new()  # the fields pybind does not expose keep the C defaults
        try:
            self._settings = Settings.from_buffer_copy(Settings.from_address(defaults))
        finally:
            _settings_free(defaults)
        for name, value in _bound_settings(py._solver.get_settings()).items():
            setattr(self._settings, name, value)
        keep = []  # the arrays behind the CSC structs, alive until setup has copied them

        def csc(M: sp.csc_matrix) -> int:
            x, i, p = (np.ascontiguousarray(M.data, float), M.indices.astype(np.int32),
                       M.indptr.astype(np.int32))
            keep.extend((x, i, p))
            return _csc_new(M.shape[0], M.shape[1], M.nnz, x.ctypes.data, i.ctypes.data,
                            p.ctypes.data)

        cP, cA = csc(P), csc(A)
        q, lo, up = np.zeros(n), -np.ones(n), np.ones(n)
        solver = _P()
        try:
            flag = _setup(ctypes.byref(solver), cP, q.ctypes.data, cA, lo.ctypes.data,
                          up.ctypes.data, n, n, ctypes.addressof(self._settings))
        finally:
            _csc_free(cP)
            _csc_free(cA)
        if flag != 0 or not solver.value:
            raise RuntimeError(f"osqp_setup failed with flag {flag}")
        self.solver = int(solver.value)
        # OSQPSolver = {settings*, solution*, info*, work*}; OSQPSolution = {x*, y*, ...}
        ptrs = (ctypes.c_void_p * 4).from_address(self.solver)
        self.info = np.ctypeslib.as_array((ctypes.c_int32 * 24).from_address(ptrs[2]))
        x_addr = ctypes.c_void_p.from_address(ptrs[1]).value
        self.x = np.ctypeslib.as_array((ctypes.c_double * n).from_address(x_addr))
        # osqp_cleanup when this object goes away, or at exit (before module teardown)
        self._finalizer = weakref.finalize(self, _cleanup, self.solver)

    @property
    def status_val(self) -> int:
        return int(self.info[INFO_STATUS_VAL])

    @property
    def iterations(self) -> int:
        return int(self.info[INFO_ITER])


    def status_text(self, status_val: int) -> str:
        """OSQP's own text for status_val (its info string, e.g. 'maximum iterations reached'),
        or the status' name if the info holds another one."""
        if status_val == self.status_val:
            return self.info[:INFO_STATUS_VAL].tobytes().split(b"\0")[0].decode("ascii", "replace")
        return status_text(status_val)

    def close(self) -> None:
        """Free the C solver (also done when the object is collected)."""
        self._finalizer()


def status_text(status_val: int) -> str:
    """A readable name for an OSQPInfo.status_val, e.g. 7 → 'max iter reached'."""
    try:
        return osqp.SolverStatus(status_val).name.removeprefix("OSQP_").lower().replace("_", " ")
    except ValueError:
        return f"status {status_val}"


@njit
def solve_tick(solver: int, H: np.ndarray, g: np.ndarray, bounds: np.ndarray, px: np.ndarray,
               nnz_p: int) -> int:
    """P ← H's upper triangle, q ← g, l, u ← bounds; then solve. Returns OSQP's exit flag
    (0: the solver ran; its status is in the info struct)."""
    n = g.shape[0]
    k = 0
    for j in range(n):
        for i in range(j + 1):
            px[k] = H[i, j]
            k += 1
    flag = update_vec(solver, g.ctypes.data, bounds[0].ctypes.data, bounds[1].ctypes.data)
    if flag == 0:
        flag = update_mat(solver, px.ctypes.data, 0, nnz_p, 0, 0, 0)
    if flag == 0:
        flag = solve(solver)
    return flag


def _check_info_layout() -> str:
    """'' if status_val and iter read from the info struct agree with the pybind interface."""
    rng = np.random.default_rng(0)
    n = 5
    A = rng.normal(size=(3, n))
    H = A.T @ A + 1e-3 * np.eye(n)
    g = rng.normal(size=n)
    bounds = np.array([-0.1 * np.ones(n), 0.1 * np.ones(n)])
    kw = dict(eps_abs=1e-7, eps_rel=0.0, max_iter=4000, polishing=False, verbose=False)
    c = OsqpC(n, check=False, **kw)
    try:
        px = np.empty(n * (n + 1) // 2)
        if solve_tick(c.solver, H, g, bounds, px, len(px)) != 0:
            return "osqp_solve failed on the layout check"
        py = osqp.OSQP()
        py.setup(P=sp.csc_matrix(np.triu(H)), q=g, A=sp.csc_matrix(np.eye(n)), l=bounds[0],
                 u=bounds[1], **kw)
        res = py.solve(raise_error=False)
        if (c.status_val, c.iterations) != (res.info.status_val, res.info.iter) or \
                np.max(np.abs(c.x - res.x)) > 1e-9:
            return (f"OSQPInfo reads status {c.status_val}, iter {c.iterations}; the pybind "
                    f"interface: {res.info.status_val}, {res.info.iter}")
        return ""
    finally:
        c.close()


@functools.cache
def available() -> tuple[bool, str]:
    """(True, '') if the C path can be used here; else (False, why). Checked once, lazily."""
    why = _LOAD_ERROR or _check_settings_layout() or _check_info_layout()
    return not why, why
