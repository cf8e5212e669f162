"""The QP controller: the gaze rows as a least-squares objective, limits as hard bounds.

Soft priority (one QP):

    min_q̇  w_g‖Jq̇ − ẋ‖² + Σᵢ wᵢ‖Aᵢq̇ − bᵢ‖² + λ‖q̇‖²_W
    s.t.   max(−v, (q_lo − q)/dt) ≤ q̇ ≤ min(v, (q_hi − q)/dt)

Strict priority (two stages): stage 1 finds the best gaze velocity the bounds allow — ẋ itself
when the least-norm exact solution fits inside them, else J·q̇₁ from a QP of the gaze rows alone;
stage 2 moves only in the gaze task's null space, q̇ = q̇_p + Z·z (J·Z = 0), minimising the
secondary terms + λ‖q̇‖²_W under the same bounds — so whatever the secondary tasks ask, the gaze
rows get exactly what stage 1 could give them.
Without active bounds and without secondary tasks, strict gives the W-least-norm q̇ = J#ẋ of
the pseudoinverse, and soft gives damped least squares with λ_pinv² = λ.

The returned q̇ is projected onto the bounds (a no-op up to the solver's tolerance), so no limit
is ever crossed; when a solver fails, a damped pseudoinverse clipped to the bounds is sent and
counted in :attr:`QpController.fallbacks`.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.controllers.backends import BACKENDS, SolverSettings
from qp_gaze.controllers.base import Controller, ControlResult, all_finite, clip_into_new
from qp_gaze.controllers.pinv import weighted_pinv
from qp_gaze.errors import NoSolutionFound
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskRows, TaskSet, TickState

# Stage 1 of strict priority: only there to make the QP strictly convex; the null space it
# leaves is decided by stage 2, so it must not bias the gaze rows.
FALLBACK_DAMPING = 0.05  # λ_max and σ threshold of the fallback's damped pseudoinverse
STAGE1_REGULARISATION = 1e-4


def _normal_equations(rows: list[TaskRows], nq: int) -> tuple[np.ndarray, np.ndarray]:
    H = np.zeros((nq, nq))
    g = np.zeros(nq)
    for r in rows:
        H += r.weight * (r.A.T @ r.A)
        g -= r.weight * (r.A.T @ r.b)
    return H, g


class QpController(Controller):
    """Args (YAML ``controller.qp``):
    solver: ``osqp`` | ``daqp`` | ``proxsuite``.
    priority: ``soft`` (weighted sum) | ``strict`` (secondary tasks inside the gaze optimum).
    damping: λ, weight of ‖q̇‖²_W.
    eps_abs, eps_rel, max_iter, polishing: solver tolerances (polishing: OSQP only).
    """

    name = "qp"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None, *, solver: str, priority: str,
                 damping: float, eps_abs: float, eps_rel: float, max_iter: int,
                 polishing: bool) -> None:
        super().__init__(model, tasks, dt, joint_weights)
        if solver not in BACKENDS:
            raise ValueError(f"unknown QP solver {solver!r}; allowed: {sorted(BACKENDS)}")
        if priority not in ("soft", "strict"):
            raise ValueError(f"priority must be 'soft' or 'strict', got {priority!r}")
        self.solver = solver
        self.priority = priority
        self.damping = damping
        self.settings = SolverSettings(eps_abs, eps_rel, max_iter, polishing)
        self.fallbacks = 0
        self.stage2_skipped = 0
        self.reset()

    def reset(self) -> None:
        """New solver workspaces (no warm start). The counters ``fallbacks`` and
        ``stage2_skipped`` are cumulative over the controller's life and are kept."""
        n, m = self.model.nq, 3 * len(self.model.eyes)
        backend = BACKENDS[self.solver]
        self._stage1 = backend(n, 0, self.settings)
        k = n - m  # dimension of the gaze task's null space
        self._stage2 = (backend(k, n, self.settings, box=False)
                        if self.priority == "strict" and k > 0 else None)
        self._reg = np.diag(self.W)
        # Soft priority's objective, assembled in place every tick (see _soft_objective).
        self._H = np.empty((n, n))
        self._Hdiag = self._H.reshape(-1)[:: n + 1]  # a view of H's diagonal
        self._g = np.empty(n)
        self._tmp = np.empty(n)
        self._damp_diag = self.damping * self.W  # the diagonal of damping·diag(W), bit for bit

    def _soft_objective(self, J: np.ndarray, b: np.ndarray, w_gaze: float,
                        sel: list[tuple[np.ndarray, np.ndarray, float]]
                        ) -> tuple[np.ndarray, np.ndarray]:
        """H = w_g·JᵀJ + Σ wᵢSᵢᵀSᵢ + λ·diag(W), g = −w_g·Jᵀb − Σ wᵢSᵢᵀbᵢ for selection rows
        (indices, b, w): JᵀJ once, the selection rows straight onto the diagonal — the same
        floating-point operations, in the same order, as _normal_equations + λ·reg."""
        H, Hd, g, tmp = self._H, self._Hdiag, self._g, self._tmp
        np.matmul(J.T, J, out=H)
        np.multiply(w_gaze, H, out=H)
        np.matmul(J.T, b, out=tmp)
        np.multiply(w_gaze, tmp, out=tmp)
        np.subtract(0.0, tmp, out=g)
        for idx, bs, w in sel:
            np.add.at(Hd, idx, w)
            np.subtract.at(g, idx, w * bs)
        Hd += self._damp_diag
        return H, g

    def _gaze_optimum(self, gaze: TaskRows, lb: np.ndarray, ub: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, int]:
        """Stage 1: the best achievable gaze velocity J·q̇₁ under the bounds.

        If the W-least-norm exact solution J#ẋ lies inside the bounds, ẋ itself is achievable
        and no QP is needed (this also avoids the ill-conditioned stage-1 QP in the common case).
        """
        Winv = 1.0 / self.W
        JWi = gaze.A * Winv
        try:
            exact = JWi.T @ np.linalg.solve(JWi @ gaze.A.T, gaze.b)
        except np.linalg.LinAlgError:
            exact = None
        if exact is not None and np.all(exact >= lb) and np.all(exact <= ub):
            return gaze.b, exact, 0
        H, g = _normal_equations([gaze], self.model.nq)
        qdot1 = self._stage1.solve(H + STAGE1_REGULARISATION * self._reg, g, lb, ub)
        # Clip so that stage 2 is exactly feasible (q̇₁ itself is a solution of it).
        qdot1 = np.clip(qdot1, lb, ub)
        return gaze.A @ qdot1, qdot1, self._stage1.iterations

    def _secondary_in_nullspace(self, J: np.ndarray, d: np.ndarray, secondary: list[TaskRows],
                                lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """Stage 2: q̇ = q̇_p + Z·z with J·q̇_p = d (W-least-norm) and J·Z = 0, so the gaze rows
        get exactly d whatever z is; z minimises the secondary terms + λ‖q̇‖²_W in the bounds.

        Runs even without secondary rows: λ‖q̇‖²_W then picks the W-least-norm q̇ among the
        gaze optima, as the pseudoinverse does.
        """
        n, m = self.model.nq, J.shape[0]
        w_is = 1.0 / np.sqrt(self.W)
        U, S, Vt = np.linalg.svd(J * w_is, full_matrices=True)
        keep = 1e-12 * S[0] < S
        qdot_p = w_is * (Vt[:m][keep].T @ ((U[:, keep].T @ d) / S[keep]))
        if self._stage2 is None:
            return qdot_p
        Z = w_is[:, None] * Vt[m:].T
        H2, g2 = _normal_equations(secondary, n)
        H2 += self.damping * self._reg
        Hz = Z.T @ H2 @ Z
        gz = Z.T @ (H2 @ qdot_p + g2)
        # Scale the objective to O(1): the solvers' dual tolerances are absolute, and
        # a tiny H (λ alone) would otherwise leave z loose by tolerance/λ.
        scale = 1.0 / max(float(np.max(np.diag(Hz))), 1e-300)
        z = self._stage2.solve(Hz * scale, gz * scale, None, None, Z, lb - qdot_p, ub - qdot_p)
        return qdot_p + Z @ z

    def _solve(self, state: TickState) -> ControlResult:
        if self.priority == "soft":
            return self._solve_soft(state)
        return self._solve_strict(state)

    def _solve_soft(self, state: TickState) -> ControlResult:
        lb, ub = self._bounds(state.q)
        J, b = self._gaze(state)
        sel = self.tasks.secondary_select(self.model, state)
        H, g = self._soft_objective(J, b, self.tasks.gaze.weight, sel)
        try:
            qdot = self._stage1.solve(H, g, lb, ub)
            if not all_finite(qdot):
                raise NoSolutionFound(self.solver, "non-finite solution")
        except Exception as exc:  # any solver fault (status, exception): send the safe command
            return self._fallback(J, b, lb, ub, exc)
        return ControlResult(clip_into_new(qdot, lb, ub), "solved", self._stage1.iterations)

    def _fallback(self, J: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                  exc: Exception) -> ControlResult:
        """The safe command when the solver fails: a damped pseudoinverse of the gaze rows
        (λ_max = ε = FALLBACK_DAMPING) clipped into the bounds, or holding still if even that is
        not finite. Counted in :attr:`fallbacks`; the next tick tries the solver again."""
        self.fallbacks += 1
        try:
            Jp, _ = weighted_pinv(J, self.W, FALLBACK_DAMPING, FALLBACK_DAMPING)
            qdot = Jp @ b
        except (np.linalg.LinAlgError, ValueError):
            qdot = np.zeros(self.model.nq)
        if not np.all(np.isfinite(qdot)):
            qdot = np.zeros(self.model.nq)
        what = exc if isinstance(exc, NoSolutionFound) else f"{type(exc).__name__}: {exc}"
        return ControlResult(np.clip(qdot, lb, ub), f"fallback: {what}")

    def _solve_strict(self, state: TickState) -> ControlResult:
        """Two stages (see the module docstring), on the plain rows (not the fast soft path)."""
        q = state.q
        lb, ub = self.velocity_bounds(q)
        gaze = self.tasks.gaze.rows(self.model, state)
        secondary = self.tasks.secondary_rows(self.model, state)
        try:
            d, qdot1, iters = self._gaze_optimum(gaze, lb, ub)
            try:
                qdot = self._secondary_in_nullspace(gaze.A, d, secondary, lb, ub)
                iters += self._stage2.iterations if self._stage2 else 0
            except Exception:
                # When bounds pin the gaze optimum, stage 2's feasible set is a thin face that
                # a first-order solver may not converge on; q̇₁ is gaze-optimal and safe, so
                # the secondary tasks just sit this tick out.
                self.stage2_skipped += 1
                qdot = qdot1
            if not np.all(np.isfinite(qdot)):
                raise NoSolutionFound(self.solver, "non-finite solution")
        except Exception as exc:  # any solver fault (status, exception): send the safe command
            return self._fallback(gaze.A, gaze.b, lb, ub, exc)
        return ControlResult(np.clip(qdot, lb, ub), "solved", iters)
