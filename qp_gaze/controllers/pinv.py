"""The paper's controller (Omrčen & Ude, eqs. 3–4), with damping near singularities.

    q̇ = J#·ẋ + N·q̇ₙ,   J# = W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹,   N = I − J#J

ẋ are the stacked gaze rows, q̇ₙ the secondary tasks folded into one joint velocity (for
selection-row tasks: their weighted average per joint; joints no task speaks for get 0).
λ is zero while the smallest singular value σ of JW^(-1/2) is above ``singular_threshold`` ε and
grows as λ² = (1 − (σ/ε)²)·damping² below it (Maciejewski & Klein). No joint limits are enforced
— that is the paper's controller; the joint-limit retreat task is its way to stay away from them.
With ``scale_to_velocity_limits`` the whole q̇ is scaled down (direction kept) to the speed limits.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.controllers.base import Controller, ControlResult
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskRows, TaskSet, TickState


def nullspace_velocity(rows: list[TaskRows], nq: int) -> np.ndarray:
    """Fold secondary task rows into one q̇ₙ: argmin Σ wᵢ‖Aᵢq̇ − bᵢ‖² + 1e-12‖q̇‖²."""
    if not rows:
        return np.zeros(nq)
    H = 1e-12 * np.eye(nq)
    g = np.zeros(nq)
    for r in rows:
        H += r.weight * r.A.T @ r.A
        g += r.weight * r.A.T @ r.b
    return np.linalg.solve(H, g)


def weighted_pinv(J: np.ndarray, W: np.ndarray, damping: float,
                  threshold: float) -> tuple[np.ndarray, float]:
    """J# = W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹ with adaptive λ; returns (J#, λ)."""
    Winv = 1.0 / W
    JWi = J * Winv
    sigma_min = float(np.linalg.svd(J * np.sqrt(Winv), compute_uv=False)[-1])
    lam2 = 0.0
    if threshold > 0 and sigma_min < threshold:
        lam2 = (1.0 - (sigma_min / threshold) ** 2) * damping**2
    M = JWi @ J.T + lam2 * np.eye(J.shape[0])
    return np.linalg.solve(M, JWi).T, float(np.sqrt(lam2))


class PinvController(Controller):
    """Args (YAML ``controller.pinv``):
    damping: largest damping λ_max.
    singular_threshold: ε, the σ_min below which damping starts.
    scale_to_velocity_limits: scale q̇ uniformly into the velocity limits.
    """

    name = "pinv"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None, *, damping: float,
                 singular_threshold: float, scale_to_velocity_limits: bool) -> None:
        super().__init__(model, tasks, dt, joint_weights)
        self.damping = damping
        self.singular_threshold = singular_threshold
        self.scale_to_velocity_limits = scale_to_velocity_limits
        self.last_lambda = 0.0

    def _solve(self, state: TickState) -> ControlResult:
        gaze = self.tasks.gaze.rows(self.model, state)
        Jp, self.last_lambda = weighted_pinv(gaze.A, self.W, self.damping,
                                             self.singular_threshold)
        qdot_n = nullspace_velocity(self.tasks.secondary_rows(self.model, state), self.model.nq)
        N = np.eye(self.model.nq) - Jp @ gaze.A
        qdot = Jp @ gaze.b + N @ qdot_n
        if self.scale_to_velocity_limits:
            ratio = float(np.max(np.abs(qdot) / self.model.velocity_limit))
            if ratio > 1.0:
                qdot = qdot / ratio
        if not np.all(np.isfinite(qdot)):
            return ControlResult(np.zeros(self.model.nq), "non-finite pseudoinverse; holding")
        return ControlResult(qdot, "solved")
