"""OSQP's C API called from compiled code: the soft tick's OSQP solve without Python in between.

The ``osqp`` wheel links OSQP 1.0's C library into its extension module and exports its API
(``osqp_setup``, ``osqp_update_data_vec``, ``osqp_update_data_mat``, ``osqp_solve``, ...). Through
pybind11 and the Python backend a solve costs ~12.5 µs; the C functions themselves ~9 µs (the
KKT refactorisation after the P update, then ~25 ADMM iterations) — `qp-gaze bench`, sections.
:class:`OsqpC` sets up its own solver through ctypes, and :func:`solve_tick` runs update + solve
from numba.

Safe by construction, or not used:

- **Build.** The C library must be the known-good build (:data:`KNOWN_GOOD`: its
  ``osqp_version()``, ``OSQP_USE_LONG`` off — ``OSQPInt`` is a C int — and ``OSQP_USE_FLOAT``
  off — ``OSQPFloat`` is a double —, the direct solver and matrix updates among its
  capabilities). Another osqp, even one that might work, is refused rather than guessed at.
- **Settings.** OSQP allocates and owns the settings struct (``OSQPSettings_new``: its size is
  the library's, so nothing it reads is past our memory), and :class:`OsqpC` writes the fields
  it sets into it by name, through :class:`Settings` — ``OSQPSettings`` of OSQP 1.0.0's
  ``osqp_api_types.h``, a prefix of the library's struct — never past ``malloc_usable_size``
  of the library's allocation. Before use, :class:`Settings` is checked against the library:
  the same field names as its Python interface exposes (none missing, none unknown but the two
  it does not expose), each reading the library's own default; then solves with non-default
  settings through both paths must give the same status, iterations and solution — a field
  written at the wrong offset (two fields with equal defaults swapped) changes those solves or
  leaves a NULL pointer, which the setup checks before making any view. Only the fields those
  solves verify are ever written (:data:`WRITABLE`).
- **Detection** (:func:`available`) catches every exception — a renamed attribute of the
  Python interface, a missing symbol — and says why; the controller then keeps osqp's Python
  interface, and the reason is logged once.
- **Lifetime and inputs.** :attr:`OsqpC.x` and :attr:`OsqpC.info` raise once the solver is
  closed (the C memory they viewed is gone); :func:`solve_tick` checks shapes, sizes and
  contiguity of what it is given against the solver's dimension and returns :data:`BAD_INPUT`
  instead of letting OSQP read past an array.

Numba cannot cache functions that call ctypes functions (their addresses change per process),
so :func:`solve_tick` compiles once per process (~0.5 s) on first use.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import weakref

import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

log = logging.getLogger(__name__)

OSQP_SOLVED = 1  # OSQPInfo.status_val of a solved problem
OSQP_MAX_ITER_REACHED = 7  # ... of a solve stopped by its iteration cap (settings.max_iter)
BAD_INPUT = -1  # solve_tick's flag for arrays that do not fit the solver (OSQP's flags are ≥ 0)

# The C library this module's layouts were written for and checked against: the osqp 1.1.3
# wheel's. Capability bits: OSQP_CAPABILITY_DIRECT_SOLVER 1, OSQP_CAPABILITY_UPDATE_MATRICES 8.
KNOWN_GOOD = {"version": "1.0.0", "OSQP_USE_LONG": False, "OSQP_USE_FLOAT": False,
              "capabilities": 1 | 8}

# OSQPInt is int in the known-good build, OSQPFloat double
_P, _I, _D = ctypes.c_void_p, ctypes.c_int, ctypes.c_double


class Settings(ctypes.Structure):
    """``OSQPSettings`` of OSQP 1.0.0 (a view into the struct the library allocates)."""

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


# Fields of OSQPSettings that osqp's Python interface does not expose (so their defaults and
# names cannot be compared with it; the cross-check solve covers allocate_solution).
NOT_IN_PYTHON = frozenset({"allocate_solution", "profiler_level"})

# OSQPInfo of OSQP 1.0.0: char status[32]; int status_val; int status_polish; 5 doubles; int iter
INFO_STATUS_VAL, INFO_ITER = 32 // 4, (32 + 4 + 4 + 5 * 8) // 4  # indices as int32 words
_INFO_WORDS = 24  # the int32 words viewed (up to and past iter; OSQPInfo is larger)

_LOAD_ERROR = ""
try:
    from osqp import ext_builtin as _ext

    _lib = ctypes.CDLL(_ext.__file__)

    def _fn(name: str, restype, *argtypes):
        f = getattr(_lib, name)
        f.restype, f.argtypes = restype, list(argtypes)
        return f

    _version = _fn("osqp_version", ctypes.c_char_p)
    _capabilities = _fn("osqp_capabilities", _I)
    _csc_new = _fn("OSQPCscMatrix_new", _P, _I, _I, _I, _P, _P, _P)
    _csc_free = _fn("OSQPCscMatrix_free", None, _P)
    _settings_new = _fn("OSQPSettings_new", _P)
    _settings_free = _fn("OSQPSettings_free", None, _P)
    _setup = _fn("osqp_setup", _I, ctypes.POINTER(_P), _P, _P, _P, _P, _P, _I, _I, _P)
    _cleanup = _fn("osqp_cleanup", _I, _P)
    update_vec = _fn("osqp_update_data_vec", _I, _P, _P, _P, _P)
    update_mat = _fn("osqp_update_data_mat", _I, _P, _P, _P, _I, _P, _P, _I)
    solve = _fn("osqp_solve", _I, _P)
except Exception as exc:
    _LOAD_ERROR = f"OSQP's C API is not reachable: {type(exc).__name__}: {exc}"

try:
    _usable = ctypes.CDLL(None).malloc_usable_size
    _usable.restype, _usable.argtypes = ctypes.c_size_t, [_P]
except (OSError, AttributeError):  # not glibc: the known-good layout's size is still checked
    _usable = None


def _field_names() -> list[str]:
    return [name for name, _ in Settings._fields_]


def _python_settings_names() -> set[str]:
    """The fields osqp's Python interface exposes on its settings struct."""
    return {k for k in _ext.OSQPSettings.__dict__ if not k.startswith("_")}


def _check_build() -> str:
    """'' if the C library is the known-good build, else what differs."""
    version = _version().decode("ascii", "replace")
    if version != KNOWN_GOOD["version"]:
        return (f"OSQP C library {version} is not the known-good {KNOWN_GOOD['version']} "
                "this module's struct layouts were checked against")
    for flag in ("OSQP_USE_LONG", "OSQP_USE_FLOAT"):
        built = bool(getattr(_ext, flag))
        if built != KNOWN_GOOD[flag]:
            return f"OSQP C library built with {flag}={'ON' if built else 'OFF'} (known good: " \
                   f"{'ON' if KNOWN_GOOD[flag] else 'OFF'})"
    caps = int(_capabilities())
    if caps & KNOWN_GOOD["capabilities"] != KNOWN_GOOD["capabilities"]:
        return f"OSQP C library capabilities {caps} lack {KNOWN_GOOD['capabilities']}"
    return ""


def _new_settings() -> tuple[int, Settings]:
    """(address, view) of a settings struct the library allocated with its defaults; free it
    with ``_settings_free``. Raises RuntimeError if our view would not fit in it."""
    p = _settings_new()
    if not p:
        raise RuntimeError("OSQPSettings_new returned NULL")
    if _usable is not None and ctypes.sizeof(Settings) > _usable(p):
        _settings_free(p)
        raise RuntimeError(f"our OSQPSettings ({ctypes.sizeof(Settings)} bytes) is larger than "
                           f"the library's allocation ({_usable(p)} bytes)")
    return p, Settings.from_address(p)


def _check_settings_layout() -> str:
    """'' if our Settings has the library's field names and reads its defaults by name."""
    ours = _field_names()
    python = _python_settings_names()
    missing = sorted(python - set(ours))
    if missing:
        return f"the library's OSQPSettings has fields our layout lacks: {', '.join(missing)}"
    unknown = sorted(set(ours) - python - NOT_IN_PYTHON)
    if unknown:
        return f"our OSQPSettings layout has fields the library does not: {', '.join(unknown)}"
    p, mine = _new_settings()
    try:
        ref = _ext.OSQPSettings()
        _ext.osqp_set_default_settings(ref)
        for name in sorted(python):
            value, got = getattr(ref, name), getattr(mine, name)
            if (float(got) if isinstance(got, float) else int(got)) != (
                    float(value) if isinstance(value, float) else int(value)):
                return f"OSQPSettings.{name} reads {got}, the library's default is {value}"
        return ""
    finally:
        _settings_free(p)


class OsqpC:
    """OSQP set up once for min ½xᵀPx + qᵀx, lb ≤ x ≤ ub (A = I), dense upper-triangular P.

    ``settings``: the keyword arguments of ``osqp.OSQP.setup`` (eps_abs, max_iter, ...), each a
    field of ``OSQPSettings`` whose offset the layout check verifies (:data:`WRITABLE`); the
    others keep the library's defaults, as in osqp's Python interface.

    Raises:
        RuntimeError: the C path is not available here (``check``), or setup failed.
        ValueError: a setting that is not a field of OSQPSettings.
    """

    def __init__(self, n: int, check: bool = True, **settings) -> None:
        ok, why = available() if check else (True, "")
        if not ok:
            raise RuntimeError(why)
        self.n = int(n)
        unknown = sorted(set(settings) - set(_field_names()))
        if unknown:
            raise ValueError(f"not OSQP settings: {', '.join(unknown)}")
        unchecked = sorted(set(settings) - WRITABLE)
        if unchecked:
            raise ValueError(f"OSQP settings whose offsets the layout check does not verify: "
                             f"{', '.join(unchecked)} (allowed: {', '.join(sorted(WRITABLE))})")
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        A = sp.csc_matrix(np.eye(n))
        keep = []  # the arrays behind the CSC structs, alive until setup has copied them

        def csc(M: sp.csc_matrix) -> int:
            x, i, p = (np.ascontiguousarray(M.data, float), M.indices.astype(np.int32),
                       M.indptr.astype(np.int32))
            keep.extend((x, i, p))
            return _csc_new(M.shape[0], M.shape[1], M.nnz, x.ctypes.data, i.ctypes.data,
                            p.ctypes.data)

        q, lo, up = np.zeros(n), -np.ones(n), np.ones(n)
        solver = _P()
        cset, view = _new_settings()
        cP, cA = csc(P), csc(A)
        try:
            for name, value in settings.items():  # by name, into the library's own struct
                setattr(view, name, value)
            flag = _setup(ctypes.byref(solver), cP, q.ctypes.data, cA, lo.ctypes.data,
                          up.ctypes.data, n, n, cset)  # copies the settings and the data
        finally:
            _csc_free(cP)
            _csc_free(cA)
            _settings_free(cset)
        if flag != 0 or not solver.value:
            raise RuntimeError(f"osqp_setup failed with flag {flag}")
        self.solver = int(solver.value)
        # osqp_cleanup when this object goes away, or at exit (before module teardown)
        self._finalizer = weakref.finalize(self, _cleanup, self.solver)
        # OSQPSolver = {settings*, solution*, info*, work*}; OSQPSolution = {x*, y*, ...}
        ptrs = (ctypes.c_void_p * 4).from_address(self.solver)
        x_addr = ctypes.c_void_p.from_address(ptrs[1]).value if ptrs[1] else None
        if not ptrs[2] or not x_addr:
            self.close()
            raise RuntimeError("OSQP's solution or info pointer is NULL after setup "
                               "(allocate_solution not set: settings written at a wrong offset?)")
        self._info = np.ctypeslib.as_array((ctypes.c_int32 * _INFO_WORDS).from_address(ptrs[2]))
        self._x = np.ctypeslib.as_array((ctypes.c_double * n).from_address(x_addr))

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def _alive(self) -> None:
        if self.closed:
            raise RuntimeError("OsqpC is closed: its solver, solution and info are freed")

    @property
    def x(self) -> np.ndarray:
        """OSQP's solution x (a view into the C solver's memory; raises once closed)."""
        self._alive()
        return self._x

    @property
    def info(self) -> np.ndarray:
        """OSQPInfo as int32 words (a view; raises once closed)."""
        self._alive()
        return self._info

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
        """Free the C solver (also done when the object is collected); the views ``x`` and
        ``info`` raise from now on."""
        self._finalizer()
        self._x = self._info = None


def status_text(status_val: int) -> str:
    """A readable name for an OSQPInfo.status_val, e.g. 7 → 'max iter reached'."""
    try:
        return osqp.SolverStatus(status_val).name.removeprefix("OSQP_").lower().replace("_", " ")
    except ValueError:
        return f"status {status_val}"


@njit
def solve_tick(solver: int, n_solver: int, H: np.ndarray, g: np.ndarray, bounds: np.ndarray,
               px: np.ndarray, nnz_p: int) -> int:
    """P ← H's upper triangle, q ← g, l, u ← bounds; then solve. Returns OSQP's exit flag
    (0: the solver ran; its status is in the info struct), or BAD_INPUT — nothing passed to
    OSQP — unless g, bounds and px are C-contiguous, g has the solver's dimension ``n_solver``,
    H is n × n, bounds 2 × n and px holds the n(n+1)/2 = nnz_p entries of P's upper triangle."""
    n = g.shape[0]
    if (n != n_solver or n < 1 or H.shape[0] != n or H.shape[1] != n or bounds.shape[0] != 2
            or bounds.shape[1] != n or nnz_p != n * (n + 1) // 2 or px.shape[0] != nnz_p
            or not (g.flags.c_contiguous and bounds.flags.c_contiguous
                    and px.flags.c_contiguous)):
        return BAD_INPUT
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


# The cross-check solves' settings. Only fields set here are ever written (OsqpC refuses
# others): every other field keeps the default the library wrote into its own struct, so what
# must be right is the offset of each field written, and each of these solves makes a field
# written at the wrong offset show — in the status, the iteration count or the solution
# (eps_abs vs eps_rel through a problem scaled by 1e3; verbose=False next to allocate_solution,
# whose default is also 1, through a NULL solution; max_iter through a cap that binds).
CHECK_SETTINGS = (
    dict(eps_abs=1e-4, eps_rel=1e-12, max_iter=4000, polishing=True, scaling=3,
         warm_starting=False, verbose=False, sigma=2e-6, alpha=1.5, check_termination=5,
         adaptive_rho_interval=25),
    dict(eps_abs=1e-12, eps_rel=1e-12, max_iter=7, polishing=False, scaling=0,
         warm_starting=True, verbose=False, check_termination=1),
)
WRITABLE = frozenset().union(*CHECK_SETTINGS)  # the fields OsqpC may write


def _check_info_layout() -> str:
    """'' if solves through our settings and info layouts agree with the Python interface's
    (status, iterations, solution) on a problem whose settings are far from the defaults."""
    rng = np.random.default_rng(0)
    n = 5
    A = rng.normal(size=(3, n))
    H = 1e3 * (A.T @ A + 1e-3 * np.eye(n))
    g = 1e3 * rng.normal(size=n)
    bounds = np.array([-0.1 * np.ones(n), 0.1 * np.ones(n)])
    for kw in CHECK_SETTINGS:
        c = OsqpC(n, check=False, **kw)
        try:
            px = np.empty(n * (n + 1) // 2)
            flag = solve_tick(c.solver, c.n, H, g, bounds, px, len(px))
            if flag != 0:
                return f"osqp_solve failed on the layout check (flag {flag})"
            py = osqp.OSQP()
            py.setup(P=sp.csc_matrix(np.triu(H)), q=g, A=sp.csc_matrix(np.eye(n)),
                     l=bounds[0], u=bounds[1], **kw)
            res = py.solve(raise_error=False)
            if (c.status_val, c.iterations) != (res.info.status_val, res.info.iter) or \
                    not np.max(np.abs(c.x - res.x)) <= 1e-12:
                return (f"a solve through our layouts gives status {c.status_val}, iter "
                        f"{c.iterations}; osqp's Python interface: {res.info.status_val}, "
                        f"{res.info.iter} (settings {kw})")
        finally:
            c.close()
    return ""


def detect() -> tuple[bool, str]:
    """(True, '') if the C path can be used here; else (False, why). Never raises."""
    try:
        why = _LOAD_ERROR or _check_build() or _check_settings_layout() or _check_info_layout()
    except Exception as exc:
        why = f"detection failed: {type(exc).__name__}: {exc}"
    return not why, why


@functools.cache
def available() -> tuple[bool, str]:
    """:func:`detect`, once per process; a refusal is logged (the controller then uses osqp's
    Python interface)."""
    ok, why = detect()
    if not ok:
        log.warning("OSQP's compiled path is off (osqp's Python interface is used): %s", why)
    return ok, why
