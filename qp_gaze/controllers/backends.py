"""QP backends on one formulation, each set up once and updated every tick:

    minimise ½ xᵀHx + gᵀx   subject to   lb ≤ x ≤ ub,   C·x = d  (C optional, fixed row count)

- :class:`OsqpBackend` — OSQP's own API: ``setup`` once with the dense sparsity pattern, then
  ``update(Px, Ax, q, l, u)`` and a warm-started ``solve`` per tick (never ``qpsolvers.solve_qp``,
  which rebuilds OSQP every call).
- :class:`DaqpBackend` — DAQP's dual active-set solver (dense; bounds as simple bounds).
- :class:`ProxsuiteBackend` — proxsuite's dense ProxQP with box constraints, warm-started.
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


class QpBackend(ABC):
    name = "backend"

    def __init__(self, n: int, n_eq: int, settings: SolverSettings) -> None:
        self.n = n
        self.n_eq = n_eq
        self.settings = settings
        self.iterations = 0

    @abstractmethod
    def solve(self, H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              C: np.ndarray | None = None, d: np.ndarray | None = None) -> np.ndarray:
        """Return x; raise :class:`NoSolutionFound` if the solver did not solve."""


class OsqpBackend(QpBackend):
    name = "osqp"

    def __init__(self, n: int, n_eq: int, settings: SolverSettings) -> None:
        import osqp

        super().__init__(n, n_eq, settings)
        self._osqp = osqp
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        A = sp.csc_matrix(np.vstack([np.eye(n), np.ones((n_eq, n))]))
        # Index arrays that read CSC value order straight out of dense H and [I; C].
        self._P_idx = _csc_coordinates(P)
        self._A_idx = _csc_coordinates(A)
        self._A_dense = np.vstack([np.eye(n), np.zeros((n_eq, n))])
        self._l = np.empty(n + n_eq)
        self._u = np.empty(n + n_eq)
        self._solver = osqp.OSQP()
        self._solver.setup(
            P=P, q=np.zeros(n), A=A, l=-np.ones(n + n_eq), u=np.ones(n + n_eq),
            eps_abs=settings.eps_abs, eps_rel=settings.eps_rel, max_iter=settings.max_iter,
            polishing=settings.polishing, warm_starting=True, verbose=False,
        )
        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)

    def solve(self, H, g, lb, ub, C=None, d=None):
        self._l[: self.n] = lb
        self._u[: self.n] = ub
        kwargs = {}
        if self.n_eq:
            self._A_dense[self.n:] = C
            self._l[self.n:] = d
            self._u[self.n:] = d
            kwargs["Ax"] = self._A_dense[self._A_idx]
        self._solver.update(q=g, l=self._l, u=self._u, Px=H[self._P_idx], **kwargs)
        res = self._solver.solve()
        self.iterations = int(res.info.iter)
        if int(res.info.status_val) != self._solved:
            raise NoSolutionFound(self.name, str(res.info.status))
        return np.asarray(res.x)


def _csc_coordinates(M: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.copy(), cols


class DaqpBackend(QpBackend):
    name = "daqp"

    def __init__(self, n: int, n_eq: int, settings: SolverSettings) -> None:
        import daqp

        super().__init__(n, n_eq, settings)
        self._daqp = daqp
        self._sense = np.zeros(n + n_eq, dtype=np.int32)
        self._sense[n:] = 5  # ACTIVE | IMMUTABLE: an equality
        self._bu = np.empty(n + n_eq)
        self._bl = np.empty(n + n_eq)
        self._A0 = np.zeros((0, n))

    def solve(self, H, g, lb, ub, C=None, d=None):
        self._bu[: self.n] = ub
        self._bl[: self.n] = lb
        A = self._A0
        if self.n_eq:
            A = np.ascontiguousarray(C)
            self._bu[self.n:] = d
            self._bl[self.n:] = d
        x, _, flag, info = self._daqp.solve(
            H, g, A, self._bu, self._bl, self._sense,
            primal_tol=self.settings.eps_abs, iter_limit=self.settings.max_iter,
        )
        self.iterations = int(info["iterations"])
        if flag != 1:
            raise NoSolutionFound(self.name, f"exit flag {flag}")
        return np.asarray(x)


class ProxsuiteBackend(QpBackend):
    name = "proxsuite"

    def __init__(self, n: int, n_eq: int, settings: SolverSettings) -> None:
        import proxsuite

        super().__init__(n, n_eq, settings)
        self._px = proxsuite.proxqp
        self._qp = proxsuite.proxqp.dense.QP(n, n_eq, 0, True)
        s = self._qp.settings
        s.eps_abs = settings.eps_abs
        s.eps_rel = settings.eps_rel
        s.max_iter = settings.max_iter
        s.verbose = False
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._initialised = False

    def solve(self, H, g, lb, ub, C=None, d=None):
        A = C if self.n_eq else None
        b = d if self.n_eq else None
        call = self._qp.update if self._initialised else self._qp.init
        call(H, g, A, b, None, None, None, lb, ub)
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
