"""QP backends on one formulation, each set up once and updated every tick:

    minimise ½ xᵀHx + gᵀx   subject to   lb ≤ x ≤ ub  (if ``box``),   cl ≤ C·x ≤ cu  (m rows)

with fixed sizes (n, m) so that every solver's workspace is built once.

- :class:`OsqpBackend` — OSQP's own API: ``setup`` once with the dense sparsity pattern, then
  ``update(Px, Ax, q, l, u)`` and a warm-started ``solve`` per tick (never ``qpsolvers.solve_qp``,
  which rebuilds OSQP every call).
- :class:`DaqpBackend` — DAQP's dual active-set solver (dense; exact active set).
- :class:`ProxsuiteBackend` — proxsuite's dense ProxQP.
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
              cu: np.ndarray | None = None) -> np.ndarray:
        """Return x; raise :class:`NoSolutionFound` if the solver did not solve."""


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
        # The compiled solver under osqp.OSQP: its update/solve wrappers cost more than the
        # update itself (a ±OSQP_INFTY clip of l, u — a no-op here, every bound is finite — a
        # derivative cache and a results namespace built per call).
        self._ext = self._solver._solver

    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None):
        nb, ext = self._nb, self._ext
        lo, up = self._l, self._u
        if nb:
            lo[:nb] = lb
            up[:nb] = ub
        Ax = None
        if self.m:
            self._A_dense[nb:] = C
            lo[nb:] = cl
            up[nb:] = cu
            Ax = self._A_dense.take(self._A_flat)
        ext.update_data_vec(g, lo, up)
        ext.update_data_mat(P_x=H.take(self._P_flat), P_i=None, A_x=Ax, A_i=None)
        ext.solve()
        info = ext.info
        self.iterations = int(info.iter)
        if int(info.status_val) != self._solved:
            raise NoSolutionFound(self.name, f"{info.status} (n={self.n})")
        return np.array(ext.solution.x)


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

    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None):
        n = self.n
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
            primal_tol=self.settings.eps_abs, iter_limit=self.settings.max_iter,
        )
        self.iterations = int(info["iterations"])
        if flag != 1:
            raise NoSolutionFound(self.name, f"exit flag {flag}")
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
        s.max_iter = settings.max_iter
        s.verbose = False
        # proxsuite's default guess: its warm start from the previous result reported false
        # primal infeasibility on 1 % of jumpy strict-priority ticks here.
        s.initial_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self._initialised = False

    def solve(self, H, g, lb, ub, C=None, cl=None, cu=None):
        call = self._qp.update if self._initialised else self._qp.init
        C, cl, cu = (C, cl, cu) if self.m else (None, None, None)
        if self.box:
            call(H, g, None, None, C, cl, cu, lb, ub)
        else:
            call(H, g, None, None, C, cl, cu)
        self._initialised = True
        self._qp.solve()
        info = self._qp.results.info
        self.iterations = int(info.iter)
        if info.status != self._px.QPSolverOutput.PROXQP_SOLVED:
            raise NoSolutionFound(self.name, str(info.status))
        return np.asarray(self._qp.results.x)


BACKENDS: dict[str, type[QpBackend]] = {
    "osqp": OsqpBackend, "daqp": DaqpBackend, "proxsuite": ProxsuiteBackend,
}
