"""The soft-priority QP of one control tick, assembled (and, for ``boxqp``, solved) in one compiled
call — the per-tick path of :class:`~qp_gaze.controllers.qp.QpController` (soft priority) — for
any set of tasks with compiled laws.

From (q, r, ṙ, t) it computes the world poses of every frame the tasks read and the Jacobians of
their origins (:mod:`qp_gaze.kernels.chain`), calls each task's law (:mod:`qp_gaze.tasks.base`)
in the task set's order, and sums what they give by row shape, without knowing their maths:

    b = primary law + Σ feed-forward laws                       (the gaze rows, J the tips')

(for a gaze target beyond the virtual links' reach, the far eyes' rows of J and b are the
pulled-back task's A and b, :func:`qp_gaze.tasks.gaze.pull_back_rows`, right after its law)
    H = w_g·JᵀJ + Σ_joint wᵢSᵢᵀSᵢ + Σ_point wᵢJᵢᵀJᵢ + λ·diag(W),
    g = −w_g·Jᵀb − Σ_joint wᵢSᵢᵀbᵢ − Σ_point wᵢJᵢᵀbᵢ,
    lb, ub = the velocity, position and braking bounds, the rate window around the last
             command sent (if given) ∩ bounds tasks                     (kernels.safety)

— the same problem as the numpy path (TaskSet.primary_rows + secondary_rows, which call the same
laws), to 1e-13 on the recorded runs of tests/test_fast_paths.py. Parameters are read from the
task set's parameter buffer every call, so live edits (the web sliders) take effect at once.

How it is generic (measured with ``qp-gaze bench`` against the hand-written kernel it replaced,
see the README): a small module is **generated** per set of laws — a dispatch ``_law(code, …)``
calling each law directly, and the entry points below — written once to a cache folder under a
name that hashes its text and the laws' source files, and imported, so numba caches it like any
other module and inlines the laws. numba's first-class functions were the other candidate: a
call through a function pointer cannot be inlined, each law then takes its arguments through
numba's generic calling convention, and a kernel taking functions as arguments cannot be cached
(it would compile in every process). A law numba cannot import by name (defined in
``__main__`` or inside a function) is compiled into an uncached kernel.

Everything the kernel reads is in three arrays besides q, r, ṙ, t and the parameters: ``ki``
(int constants: sizes, offsets, the chain's table, the task layout, the laws' ``ci``), ``kf``
(float constants: the chain's placements, the joint constants, the laws' ``cf``) and ``ws``
(the workspace: poses, signals, x, J, b, H, g, bounds, q̇ …) — a call passes eight arguments.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from numba import njit

from qp_gaze.kernels import box_qp, chain, osqp_c, safety
from qp_gaze.kernels.chain import Chain, tips_jacobian
from qp_gaze.kernels.safety import rate_window, velocity_bounds
from qp_gaze.model import HeadModel
from qp_gaze.tasks import BOUNDS, JOINT, POINT, Task, TaskSet, gaze
from qp_gaze.tasks.base import N_SIGNALS, S_R, S_RDOT, S_T, S_TWIST

log = logging.getLogger(__name__)

BAD_Q, BAD_R, BAD_RDOT = 1, 2, 4  # bits of the "non-finite input" mask

# ki's header: sizes, then offsets into ki, kf and ws
_N, _NROWS, _NF, _M, _NT, _NFF, _MAXROWS = 0, 1, 2, 3, 4, 5, 6
_IROWS, _ILAYOUT, _ICI, _ISCR, _ISTATE = 7, 8, 9, 10, 11
_CROWS, _CCONST, _CCF = 12, 13, 14
_WPOSE, _WS, _WX, _WJ, _WB, _WBS, _WH, _WG, _WBND, _WQD, _WPX, _WWORK = range(15, 27)
_KP = 27  # where the gaze task's kp sits in P (its pull-back beyond reach), −1: no gaze task
_WPREV = 28  # the last command sent (the rate window's centre; NaN: no window)
_HEADER = 29
_LAYOUT = 12  # ints per task: code, shape, p0, p1, cf0, cf1, ci0, ci1, f0, f1, weight, j0
N_CONST = 8  # rows of the joint constants: lower, upper, v_max, λ·W, rest, a_max, lag, stop


@njit(cache=True)
def views(ki, kf, ws):
    """The arrays inside ki, kf and ws (see the module docstring)."""
    n, n_rows, nf, mr = ki[_N], ki[_NROWS], ki[_NF], ki[_MAXROWS]
    nt = ki[_NT]
    rows_i = ki[ki[_IROWS]:ki[_IROWS] + 3 * n_rows].reshape((n_rows, 3))
    layout = ki[ki[_ILAYOUT]:ki[_ILAYOUT] + _LAYOUT * nt].reshape((nt, _LAYOUT))
    ci = ki[ki[_ICI]:ki[_ISCR]]
    rows = ki[ki[_ISCR]:ki[_ISCR] + mr]
    state = ki[ki[_ISTATE]:ki[_ISTATE] + n]
    rows_f = kf[ki[_CROWS]:ki[_CROWS] + 15 * n_rows].reshape((n_rows, 15))
    const = kf[ki[_CCONST]:ki[_CCONST] + N_CONST * n].reshape((N_CONST, n))
    cf = kf[ki[_CCF]:]
    pose = ws[ki[_WPOSE]:ki[_WPOSE] + 12 * (n_rows + 2)].reshape((n_rows + 2, 12))
    s = ws[ki[_WS]:ki[_WS] + N_SIGNALS]
    x = ws[ki[_WX]:ki[_WX] + 3 * nf]
    J = ws[ki[_WJ]:ki[_WJ] + 3 * nf * n].reshape((3 * nf, n))
    b = ws[ki[_WB]:ki[_WB] + ki[_M]]
    bs = ws[ki[_WBS]:ki[_WBS] + 2 * mr]
    H = ws[ki[_WH]:ki[_WH] + n * n].reshape((n, n))
    g = ws[ki[_WG]:ki[_WG] + n]
    bounds = ws[ki[_WBND]:ki[_WBND] + 2 * n].reshape((2, n))
    qdot = ws[ki[_WQD]:ki[_WQD] + n]
    px = ws[ki[_WPX]:ki[_WPX] + n * (n + 1) // 2]
    work = ws[ki[_WWORK]:ki[_WWORK] + (n + 2) * n].reshape((n + 2, n))
    return (rows_i, layout, ci, rows, state, rows_f, const, cf, pose, s, x, J, b, bs, H, g,
            bounds, qdot, px, work)


@njit(cache=True)
def _finite_mask(q: np.ndarray, r: np.ndarray, rdot: np.ndarray) -> int:
    mask = 0
    for v in q:
        if not math.isfinite(v):
            mask |= BAD_Q
    for v in r:
        if not math.isfinite(v):
            mask |= BAD_R
    for v in rdot:
        if not math.isfinite(v):
            mask |= BAD_RDOT
    return mask


@njit(cache=True)
def prepare(q, r, rdot, t, dt, ki, kf, ws) -> int:
    """The part of a tick before the laws: the finite check (returns its mask; nothing else is
    done unless 0), the signals, the kinematics and the velocity bounds."""
    mask = _finite_mask(q, r, rdot)
    if mask:
        return mask
    (rows_i, _, _, _, _, rows_f, const, _, pose, s, x, J, _, _, _, _, bounds, _, _,
     _) = views(ki, kf, ws)
    s[S_T] = t
    for a in range(3):
        s[S_R + a] = r[a]
        s[S_RDOT + a] = rdot[a]
    tips_jacobian(q, rows_f, rows_i, pose, x, J)
    velocity_bounds(q, const[0], const[1], const[2], const[5], const[6], const[7], dt,
                    bounds[0], bounds[1])
    prev = ws[ki[_WPREV]:ki[_WPREV] + q.shape[0]]
    rate_window(prev, const[5], dt, bounds[0], bounds[1])  # (no window where prev is NaN)
    return 0


@njit(cache=True)
def primary_normal(J, b, H, g, m, w) -> None:
    """H = w·JᵀJ (upper triangle, mirrored), g = −w·Jᵀb over the primary's m rows."""
    n = H.shape[0]
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += J[k, i] * b[k]
        g[i] = -(w * acc)
        for j in range(i, n):
            acc = 0.0
            for k in range(m):
                acc += J[k, i] * J[k, j]
            H[i, j] = H[j, i] = w * acc


@njit(cache=True)
def add_rows(shape, H, g, J, j0, rows, b, bounds, nrows, w) -> None:
    """Add one non-primary task's nrows rows (by shape) to H, g or the bounds."""
    if shape == JOINT:  # q̇_i ≈ b: H_ii += w, g_i −= w·b
        for k in range(nrows):
            i = rows[k]
            H[i, i] += w
            g[i] -= w * b[k]
    elif shape == POINT:  # J_k·q̇ ≈ b_k over the task's own Jacobian rows
        n = H.shape[0]
        for i in range(n):
            acc = 0.0
            for k in range(nrows):
                acc += J[j0 + k, i] * b[k]
            g[i] -= w * acc
            for j in range(i, n):
                acc = 0.0
                for k in range(nrows):
                    acc += J[j0 + k, i] * J[j0 + k, j]
                H[i, j] += w * acc
                if j != i:
                    H[j, i] = H[i, j]
    elif shape == BOUNDS:  # [lb, ub] ∩= [lo, hi], projected into [lb, ub] if they miss
        for k in range(nrows):
            i = rows[k]
            a, c = bounds[0, i], bounds[1, i]
            lo = min(max(b[2 * k], a), c)
            hi = min(max(b[2 * k + 1], a), c)
            bounds[0, i] = lo
            bounds[1, i] = max(hi, lo)


@njit(cache=True)
def add_damping(H, damp) -> None:
    for i in range(H.shape[0]):
        H[i, i] += damp[i]


# The generated module: its imports of the laws, the dispatch, and the entry points.
_TEMPLATE = '''"""Generated by qp_gaze.kernels.soft_tick for the laws {names} — do not edit."""
import math

from numba import njit

from qp_gaze.kernels import osqp_c
from qp_gaze.kernels.box_qp import solve_box_qp
from qp_gaze.kernels.soft_tick import add_damping, add_rows, prepare, primary_normal, views
from qp_gaze.tasks.gaze import pull_back_rows
{imports}


@njit(cache={cache})
def _law(code, q, s, F, p, cf, ci, rows, b):
{dispatch}
    return 0


@njit(cache={cache})
def assemble(q, r, rdot, t, dt, P, ki, kf, ws):
    mask = prepare(q, r, rdot, t, dt, ki, kf, ws)
    if mask:
        return mask
    (rows_i, layout, ci_all, rows, _, rows_f, const, cf_all, pose, s, x, J, b, bs, H, g, bounds,
     _, _, _) = views(ki, kf, ws)
    n_rows, nf, nff, kp = ki[{NROWS}], ki[{NF}], ki[{NFF}], ki[{KP}]
    frames = pose[n_rows - nf:n_rows]
    for k in range(layout.shape[0]):
        L = layout[k]
        shape = L[1]
        w = P[L[10]] if L[10] >= 0 else 0.0
        out = b if k <= nff else bs
        nrows = 0
        if k <= nff or shape == {BOUNDS} or w > 0.0:
            nrows = _law(L[0], q, s, frames[L[8]:L[9]], P[L[2]:L[3]], cf_all[L[4]:L[5]],
                         ci_all[L[6]:L[7]], rows, out)
        if k == 0 and kp >= 0:  # the gaze task: a target beyond reach is pulled back
            pull_back_rows(q, s, P[kp], const[0], const[1], rows_f, rows_i, pose, n_rows - nf,
                           x, J, b)
        if k == nff:
            primary_normal(J, b, H, g, ki[{M}], P[layout[0, 10]])
        elif k > nff and nrows > 0:
            add_rows(shape, H, g, J, L[11], rows, bs, bounds, nrows, w)
    add_damping(H, const[3])
    return 0


@njit(cache={cache})
def assemble_and_solve(q, r, rdot, t, dt, P, ki, kf, ws, max_iter):
    mask = assemble(q, r, rdot, t, dt, P, ki, kf, ws)
    if mask:
        return mask, 0
    (_, _, _, _, state, _, _, _, _, _, _, _, _, _, H, g, bounds, qdot, _, work) = views(ki, kf, ws)
    code = solve_box_qp(H, g, bounds[0], bounds[1], qdot, work, state, max_iter)
    return 0, code


@njit  # not cached: it calls OSQP through ctypes (see qp_gaze.kernels.osqp_c)
def assemble_and_solve_osqp(q, r, rdot, t, dt, P, ki, kf, ws, solver, sol_x, info):
    mask = assemble(q, r, rdot, t, dt, P, ki, kf, ws)
    if mask:
        return mask, 0, 0, 0, True
    (_, _, _, _, _, _, _, _, _, _, _, _, _, _, H, g, bounds, qdot, px, _) = views(ki, kf, ws)
    flag = osqp_c.solve_tick(solver, sol_x.shape[0], H, g, bounds, px, px.shape[0])
    finite = True
    for i in range(qdot.shape[0]):
        v = sol_x[i]
        finite = finite and math.isfinite(v)
        qdot[i] = min(max(v, bounds[0, i]), bounds[1, i])
    return 0, flag, info[osqp_c.INFO_STATUS_VAL], info[osqp_c.INFO_ITER], finite
'''


class NotCompiled(Exception):
    """Some task has no compiled law: the soft QP must run on the numpy path."""

    def __init__(self, tasks: list[Task]) -> None:
        self.tasks = tasks
        super().__init__(", ".join(f"{t.name} ({type(t).__name__})" for t in tasks))


def _importable(fn) -> tuple[str, str] | None:
    """(module, name) under which the generated module can import ``fn``, or None."""
    py = getattr(fn, "py_func", fn)
    mod, qual = py.__module__, py.__qualname__
    if mod == "__main__" or "<locals>" in qual or "." in qual:
        return None
    m = sys.modules.get(mod)
    if m is None or getattr(m, qual, None) is not fn or not getattr(m, "__file__", None):
        return None
    return mod, qual


def _cache_dir() -> Path:
    """Where generated kernels live: next to this module's numba cache if writable, else the
    numba cache dir the user chose, else the user's cache."""
    here = Path(__file__).resolve().parent / "__pycache__" / "generated"
    for d in (here, os.environ.get("NUMBA_CACHE_DIR"), Path.home() / ".cache" / "qp_gaze"):
        if d is None:
            continue
        d = Path(d) / "soft_tick" if d is not here else d
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    return Path(tempfile.gettempdir())


_MODULES: dict[tuple, object] = {}


def kernel_module(laws: list) -> object:
    """The generated module dispatching ``laws`` (code k calls laws[k]), built once per process
    and per set of laws."""
    key = tuple(id(f) for f in laws)
    mod = _MODULES.get(key)
    if mod is not None:
        return mod
    where = [_importable(f) for f in laws]
    cache = all(w is not None for w in where)
    imports, dispatch, injected = [], [], {}
    for k, (f, w) in enumerate(zip(laws, where, strict=True)):
        if w is not None:
            imports.append(f"from {w[0]} import {w[1]} as _law{k}")
        else:
            injected[f"_law{k}"] = f
        dispatch.append(f"    if code == {k}:\n        return _law{k}(q, s, F, p, cf, ci, rows, b)")
    names = ", ".join(f"{w[0]}.{w[1]}" if w else getattr(f, "__qualname__", "?")
                      for f, w in zip(laws, where, strict=True))
    text = _TEMPLATE.format(names=names, imports="\n".join(imports), cache=cache,
                            dispatch="\n".join(dispatch), NROWS=_NROWS, NF=_NF, NFF=_NFF,
                            M=_M, KP=_KP, BOUNDS=BOUNDS)
    digest = hashlib.sha1(text.encode())
    for m in sorted({*(w[0] for w in where if w), __name__, chain.__name__, box_qp.__name__,
                     osqp_c.__name__, safety.__name__, gaze.__name__}):
        digest.update(Path(sys.modules[m].__file__).read_bytes())
    name = f"qp_gaze_soft_tick_{digest.hexdigest()[:16]}"
    if cache:
        path = _cache_dir() / f"{name}.py"
        if not path.exists():  # written once: numba's cache index keys on its time stamp
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    else:
        import types

        mod = types.ModuleType(name)
        mod.__dict__.update(injected)
        exec(compile(text, f"<{name}>", "exec"), mod.__dict__)
        log.info("soft tick: laws %s are not importable by name; their kernel is compiled "
                 "in this process (not cached)", names)
    _MODULES[key] = mod
    return mod


class SoftTick:
    """Buffers and constants of the compiled soft tick for one (model, tasks, dt, W, λ).

    After :meth:`assemble` (or a solve) the views ``x, J, b`` (the primary's rows: tips, their
    Jacobian — the pulled-back rows' A for a target beyond reach — the gaze velocities),
    ``H, g, lb, ub`` and ``qdot`` hold this tick's problem; they are overwritten by the next
    call.

    Raises:
        NotCompiled: a task has no compiled law (the caller uses the numpy path).
    """

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float, W: np.ndarray,
                 damping: float) -> None:
        plain = [t for t in tasks if not type(t).compiled]
        if plain:
            raise NotCompiled(plain)
        self.model, self.tasks, self.dt = model, tasks, float(dt)
        order = ([tasks.primary, *tasks.feedforward, *tasks.secondary, *tasks.bounds])
        laws: list = []
        for t in order:
            if type(t).law not in laws:
                laws.append(type(t).law)
        self._module = kernel_module(laws)
        n = model.nq
        frames: list[str] = []
        layout, ci, cf = [], [], []
        n_ci = n_cf = 0
        max_rows = 1
        for t in order:
            bd = t.bind(model)
            p0 = tasks.offsets[t.name]
            wslot = p0 + type(t).params.index("weight") if "weight" in type(t).params else -1
            f0 = len(frames)
            frames.extend(bd.frames)
            layout.append([laws.index(type(t).law), t.shape, p0, p0 + t._p.size, n_cf,
                           n_cf + bd.cf.size, n_ci, n_ci + bd.ci.size, f0, len(frames), wslot,
                           3 * f0])
            cf.append(bd.cf)
            ci.append(bd.ci)
            n_cf += bd.cf.size
            n_ci += bd.ci.size
            max_rows = max(max_rows, bd.max_rows)
        columns = {name: i for i, name in enumerate(model.names)}
        ids = [model.frame_id(f) for f in frames]
        self.chain = Chain.from_pinocchio(model.pin_model, columns, ids)
        n_rows, nf, m = self.chain.rows_f.shape[0], len(frames), 3 * len(model.eyes)
        const = np.array([model.lower, model.upper, model.velocity_limit, damping * W,
                          model.rest, model.deceleration_limit, model.servo_lag,
                          model.stop_margin], dtype=float)
        ki = np.zeros(_HEADER, np.int64)
        ki[[_N, _NROWS, _NF, _M, _NT, _NFF, _MAXROWS]] = (n, n_rows, nf, m, len(order),
                                                          len(tasks.feedforward), max_rows)
        prim = tasks.primary
        ki[_KP] = (tasks.offsets[prim.name] + type(prim).params.index("kp")
                   if isinstance(prim, gaze.GazeTask) else -1)
        ints = [self.chain.rows_i.reshape(-1), np.array(layout, np.int64).reshape(-1),
                np.concatenate([np.zeros(0, np.int64), *ci]).astype(np.int64),
                np.zeros(max_rows, np.int64), np.zeros(n, np.int64)]
        o = _HEADER
        for slot, a in zip((_IROWS, _ILAYOUT, _ICI, _ISCR, _ISTATE), ints, strict=True):
            ki[slot] = o
            o += a.size
        self.ki = np.concatenate([ki, *ints]).astype(np.int64)
        floats = [self.chain.rows_f.reshape(-1), const.reshape(-1),
                  np.concatenate([np.zeros(0), *cf]).astype(float)]
        o = 0
        for slot, a in zip((_CROWS, _CCONST, _CCF), floats, strict=True):
            self.ki[slot] = o
            o += a.size
        self.kf = np.concatenate(floats)
        sizes = {_WPOSE: 12 * (n_rows + 2), _WS: N_SIGNALS, _WX: 3 * nf, _WJ: 3 * nf * n,
                 _WB: m, _WBS: 2 * max_rows, _WH: n * n, _WG: n, _WBND: 2 * n, _WQD: n,
                 _WPX: n * (n + 1) // 2, _WWORK: (n + 2) * n, _WPREV: n}
        o = 0
        for slot in sorted(sizes):
            self.ki[slot] = o
            o += sizes[slot]
        self.ws = np.zeros(o)
        (_, _, _, _, self._state, _, self.const, _, _, _, x, J, self.b, _, self.H, self.g,
         self.bounds, self.qdot, _, _) = views(self.ki, self.kf, self.ws)
        self.x, self.J = x[:m], J[:m]
        self.lb, self.ub = self.bounds[0], self.bounds[1]
        #: the last command sent, centre of the rate window (NaN: none; set by the caller)
        self.prev = self.ws[self.ki[_WPREV]:self.ki[_WPREV] + n]
        self.prev[:] = np.nan
        self.P = tasks.params
        # the OSQP kernel's arguments that never change, bound to one OsqpC (which this holds,
        # so the C memory its views point into stays alive)
        self._osqp: tuple[osqp_c.OsqpC | None, tuple] = (None, ())

    def set_twist(self, twist: np.ndarray) -> None:
        """The base twist (v, ω) the next ticks' laws read (``s[S_TWIST:S_TWIST + 6]``; the
        tick's other signals are written by every call, this one only here)."""
        o = self.ki[_WS] + S_TWIST
        self.ws[o:o + 6] = twist

    def assemble(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float) -> int:
        """Build this tick's problem; returns the non-finite-input mask (BAD_Q | BAD_R | ...)."""
        return self._module.assemble(q, r, rdot, t, self.dt, self.P, self.ki, self.kf, self.ws)

    def solve_osqp(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float,
                   solver: osqp_c.OsqpC) -> tuple[int, int, int, int, bool]:
        """Build and solve with OSQP's C API; returns (mask, OSQP's exit flag, its status_val,
        its iterations, whether its solution is finite); qdot ← the solution clipped into the
        bounds.

        Raises:
            RuntimeError: ``solver`` is closed (its C memory is freed).
        """
        bound, args = self._osqp
        if solver.closed:
            self._osqp = (None, ())
            raise RuntimeError("solve_osqp: the OsqpC solver is closed")
        if bound is not solver:
            args = (self.P, self.ki, self.kf, self.ws, solver.solver, solver.x, solver.info)
            self._osqp = (solver, args)
        return self._module.assemble_and_solve_osqp(q, r, rdot, t, self.dt, *args)

    def solve(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float,
              max_iter: int) -> tuple[int, int]:
        """Build and solve with the compiled box QP; returns (mask, iterations or code < 0);
        qdot ← its answer, unclipped (the caller clips it into lb, ub)."""
        return self._module.assemble_and_solve(q, r, rdot, t, self.dt, self.P, self.ki, self.kf,
                                               self.ws, max_iter)

