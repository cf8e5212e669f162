"""The QP controller: the gaze rows as a least-squares objective, limits as hard bounds.

Soft priority (one QP):

    min_q̇  w_g‖Jq̇ − ẋ‖² + Σᵢ wᵢ‖Aᵢq̇ − bᵢ‖² + λ‖q̇‖²_W
    s.t.   max(−v, (q_lo − q)/dt) ≤ q̇ ≤ min(v, (q_hi − q)/dt)

Strict priority (two QPs): stage 1 solves the gaze rows alone under the bounds, giving q̇₁;
stage 2 minimises the secondary terms + λ‖q̇‖²_W subject to the same bounds *and* Jq̇ = Jq̇₁, so
whatever the secondary tasks ask, the gaze rows get exactly what stage 1 could give them.
Without active bounds and with W = I this equals the pseudoinverse q̇ = J⁺ẋ + N·q̇ₙ.

The returned q̇ is projected onto the bounds (a no-op up to the solver's tolerance), so no limit
is ever crossed; when a solver fails, a damped pseudoinverse clipped to the bounds is sent and
counted in :attr:`QpController.fallbacks`.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.controllers.backends import BACKENDS, SolverSettings
from qp_gaze.controllers.base import Controller, ControlResult
from qp_gaze.controllers.pinv import weighted_pinv
from qp_gaze.errors import NoSolutionFound
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskRows, TaskSet, TickState

# Stage 1 of strict priority: only there to make the QP strictly convex; the null space it
# leaves is decided by stage 2, so it must not bias the gaze rows.
STAGE1_REGULARISATION = 1e-9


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
        self.reset()

    def reset(self) -> None:
        n, m = self.model.nq, 3 * len(self.model.eyes)
        backend = BACKENDS[self.solver]
        self._stage1 = backend(n, 0, self.settings)
        self._stage2 = backend(n, m, self.settings) if self.priority == "strict" else None
        self._reg = np.diag(self.W)

    def _solve(self, state: TickState) -> ControlResult:
        q = state.q
        lb, ub = self.velocity_bounds(q)
        gaze = self.tasks.gaze.rows(self.model, state)
        secondary = self.tasks.secondary_rows(self.model, state)
        try:
            if self.priority == "soft":
                H, g = _normal_equations([gaze, *secondary], self.model.nq)
                qdot = self._stage1.solve(H + self.damping * self._reg, g, lb, ub)
                iters = self._stage1.iterations
            else:
                H, g = _normal_equations([gaze], self.model.nq)
                qdot = self._stage1.solve(H + STAGE1_REGULARISATION * self._reg, g, lb, ub)
                iters = self._stage1.iterations
                if secondary:
                    H2, g2 = _normal_equations(secondary, self.model.nq)
                    qdot = self._stage2.solve(H2 + self.damping * self._reg, g2, lb, ub,
                                              gaze.A, gaze.A @ qdot)
                    iters += self._stage2.iterations
            if not np.all(np.isfinite(qdot)):
                raise NoSolutionFound(self.solver, "non-finite solution")
        except NoSolutionFound as exc:
            self.fallbacks += 1
            Jp, _ = weighted_pinv(gaze.A, self.W, 0.05, 0.05)
            qdot = Jp @ gaze.b
            if not np.all(np.isfinite(qdot)):
                qdot = np.zeros(self.model.nq)
            return ControlResult(np.clip(qdot, lb, ub), f"fallback: {exc}")
        return ControlResult(np.clip(qdot, lb, ub), "solved", iters)
