"""QP backends on one formulation, each set up once and updated every tick:

    minimise ½ xᵀHx + gᵀx   subject to   lb ≤ x ≤ ub  (if ``box``),   cl ≤ C·x ≤ cu  (m rows)

with fixed sizes (n, m) so that every solver's workspace is built once.

- :class:`OsqpBackend` — OSQP's own API: ``setup`` once with the dense sparsity pattern, then
  ``update(Px, Ax, q, l, u)`` and a warm-started ``solve`` per tick (never ``qpsolvers.solve_qp``,
  which rebuilds OSQP every call).
- :class:`DaqpBackend` — DAQP's dual active-set solver (dense; exact active set).
- :class:`ProxsuiteBackend` — proxsuite's dense ProxQP.

No solve may block the control loop: every backend stops at an iteration cap and reports that
as a failure (:class:`NoSolutionFound` whose status says ``iteration cap``), which the controller
turns into a counted fallback. The caps are iteration counts, not wall time, so that a solve is
the same on a loaded machine as on a quiet one. ``max_iter`` caps OSQP's ADMM iterations, DAQP's
active-set iterations (and the compiled box QP's); proxsuite's ProxQP runs up to
``proxsuite_max_iter`` outer (proximal) iterations of up to ``proxsuite_max_iter_in`` inner
(semi-smooth Newton) ones each, so its work is capped at their product: with its defaults
(10 000 × 1 500) one strict-priority stage-2 solve took 6·10⁶ inner iterations, 10–30 s.
A caller may lower ``max_iter`` for one solve (``solve(..., max_iter=k)``: strict priority's
stage 2 gets what stage 1 left of the tick's budget).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from qp_gaze.errors import NoSolutionFound


@dataclass
class SolverSettings:
    eps_abs: float
    eps_rel: float
    max_iter: int
    polishing: bool
    scaling: int  # OSQP only: Ruiz equilibration passes (0: off)
    proxsuite_max_iter: int  # proxsuite only: outer (proximal) iterations per solve
    proxsuite_max_iter_in: int  # proxsuite only: inner iterations per outer iteration


CAPPED = "iteration cap reached"  # in the status of every capped solve


def capped(solver: str, detail: str) -> NoSolutionFound:
    """The failure of a solve stopped by its iteration cap (a counted fallback)."""
    return NoSolutionFound(solver, f"{CAPPED} ({detail})")


class QpBackend(ABC):
    name = "backend"

    def __init__(self, n: int, m: int, settings: SolverSettings, box: bool = True) -> None:
        self.n = n
        self.m = m
        self.box = box
        self.settings = settings
        self.iterations = 0

    @abstractmethod
    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray | None, ub: np.ndarray | None,
              C: np.ndarray | None = None, cl: np.ndarray | None = None,
              cu: np.ndarray | None = None, max_iter: int | None = None) -> np.ndarray:
        """Return x; raise :class:`NoSolutionFound` if the solver did not solve (its status
        says ``iteration cap reached`` if it stopped at its cap). ``max_iter``: this solve's
        cap if lower than ``settings.max_iter`` (not used by proxsuite, capped by its own)."""

    def cap(self, max_iter: int | None) -> int:
        """This solve's iteration cap: ``settings.max_iter``, or ``max_iter`` if lower (≥ 1)."""
        cap = self.settings.max_iter
        return cap if max_iter is None else max(1, min(cap, int(max_iter)))


def osqp_settings(settings: SolverSettings) -> dict:
    """The keyword arguments of ``osqp.OSQP.setup`` for ``settings`` (every OSQP path)."""
    return dict(eps_abs=settings.eps_abs, eps_rel=settings.eps_rel, max_iter=settings.max_iter,
                polishing=settings.polishing, scaling=settings.scaling, warm_starting=True,
                verbose=False)


def _csc_coordinates(M: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.copy(), cols


def _flat(idx: tuple[np.ndarray, np.ndarray], ncols: int) -> np.ndarray:
    """Flat (C-order) positions of (rows, cols) in a dense matrix with ``ncols`` columns."""
    return idx[0] * ncols + idx[1]


class OsqpBackend(QpBackend):
    name = "osqp"

    def __init__(self, n: int, m: int, settings: SolverSettings, box: bool = True) -> None:
        import osqp

        super().__init__(n, m, settings, box)
        nb = n if box else 0
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        A_dense = np.vstack([np.eye(nb, n), np.ones((m, n))])
        A = sp.csc_matrix(A_dense)
        # Index arrays that read CSC value order straight out of dense H and [I; C].
        self._P_idx = _csc_coordinates(P)
        self._A_idx = _csc_coordinates(A)
        self._P_flat = _flat(self._P_idx, n)
        self._A_flat = _flat(self._A_idx, n)
        self._A_dense = np.vstack([np.eye(nb, n), np.zeros((m, n))])
        self._nb = nb
        self._l = np.empty(nb + m)
        self._u = np.empty(nb + m)
        self._solver = osqp.OSQP()
        self._solver.setup(P=P, q=np.zeros(n), A=A, l=-np.ones(nb + m), u=np.ones(nb + m),
                           **osqp_settings(settings))
        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self._max_iter_reached = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
        self._max_iter = settings.max_iter  # the cap OSQP holds now

    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None, max_iter=None):
        nb, solver = self._nb, self._solver
        lo, up = self._l, self._u
        cap = self.cap(max_iter)
        if cap != self._max_iter:
            solver.update_settings(max_iter=cap)
            self._max_iter = cap
        if nb:
            lo[:nb] = lb
            up[:nb] = ub
        Ax = None
        if self.m:
            self._A_dense[nb:] = C
            lo[nb:] = cl
            up[nb:] = cu
            Ax = self._A_dense.take(self._A_flat)
        # osqp's public interface (its update clips l, u to ±OSQP_INFTY: a no-op here)
        solver.update(q=g, l=lo, u=up, Px=H.take(self._P_flat), Ax=Ax)
        res = solver.solve(raise_error=False)
        info = res.info
        self.iterations = int(info.iter)
        status = int(info.status_val)
        if status == self._max_iter_reached:
            raise capped(self.name, f"{cap} iterations, n={self.n}")
        if status != self._solved:
            raise NoSolutionFound(self.name, f"{info.status} (n={self.n})")
        return np.array(res.x)


# DAQP's exit flags of failed solves (-4: its iteration limit, a capped solve)
_DAQP_ITERLIMIT = -4
_DAQP_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -5: "non-convex",
               -6: "overdetermined initial active set"}


class DaqpBackend(QpBackend):
    name = "daqp"
    _INF = 1e30  # DAQP's infinity

    def __init__(self, n: int, m: int, settings: SolverSettings, box: bool = True) -> None:
        import daqp

        super().__init__(n, m, settings, box)
        self._daqp = daqp
        self._sense = np.zeros(n + m, dtype=np.int32)
        self._bu = np.full(n + m, self._INF)
        self._bl = np.full(n + m, -self._INF)
        self._C = np.zeros((m, n))


    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None, max_iter=None):
        n = self.n
        cap = self.cap(max_iter)
        if self.box:
            self._bu[:n] = ub
            self._bl[:n] = lb
        if self.m:
            self._C[:] = C
            self._bu[n:] = cu
            self._bl[n:] = cl
            self._sense[n:] = np.where(cl == cu, 5, 0)  # 5 = ACTIVE | IMMUTABLE: equality
        x, _, flag, info = self._daqp.solve(
            H, g, self._C, self._bu, self._bl, self._sense,
            primal_tol=self.settings.eps_abs, iter_limit=cap,
        )
        self.iterations = int(info["iterations"])
        if flag == _DAQP_ITERLIMIT:
            raise capped(self.name, f"{cap} iterations")
        if flag != 1:
            raise NoSolutionFound(self.name, f"exit flag {flag} ({_DAQP_FLAGS.get(flag, '?')})")
        return np.asarray(x)


class ProxsuiteBackend(QpBackend):
    name = "proxsuite"

    def __init__(self, n: int, m: int, settings: SolverSettings, box: bool = True) -> None:
        import proxsuite

        super().__init__(n, m, settings, box)
        self._px = proxsuite.proxqp
        self._qp = proxsuite.proxqp.dense.QP(n, 0, m, box)
        s = self._qp.settings
        s.eps_abs = settings.eps_abs
        s.eps_rel = settings.eps_rel
        s.max_iter = settings.proxsuite_max_iter
        s.max_iter_in = settings.proxsuite_max_iter_in
        s.verbose = False
        # proxsuite's default guess: its warm start from the previous result reported false
        # primal infeasibility on 1 % of jumpy strict-priority ticks here.
        s.initial_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self._initialised = False

    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None, max_iter=None):
        call = self._qp.update if self._initialised else self._qp.init
        C, cl, cu = (C, cl, cu) if self.m else (None, None, None)
        if self.box:
            call(H, g, None, None, C, cl, cu, lb, ub)
        else:
            call(H, g, None, None, C, cl, cu)
        self._initialised = True
        self._qp.solve()
        info = self._qp.results.info
        self.iterations = int(info.iter)  # inner iterations, ≤ max_iter·(max_iter_in + 1)
        if info.status == self._px.QPSolverOutput.PROXQP_MAX_ITER_REACHED:
            s = self.settings
            raise capped(self.name, f"{int(info.iter_ext)} outer, {self.iterations} inner "
                         f"iterations; caps {s.proxsuite_max_iter} × {s.proxsuite_max_iter_in}")
        if info.status != self._px.QPSolverOutput.PROXQP_SOLVED:
            raise NoSolutionFound(self.name, str(info.status))
        return np.asarray(self._qp.results.x)


BACKENDS: dict[str, type[QpBackend]] = {
    "osqp": OsqpBackend, "daqp": DaqpBackend, "proxsuite": ProxsuiteBackend,
}
