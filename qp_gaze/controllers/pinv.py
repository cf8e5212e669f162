"""The paper's controller (Omrčen & Ude, eqs. 3–4), with damping near singularities.

    q̇ = J#·ẋ + N·q̇ₙ,   J# = W⁻¹Jᵀ(JW⁻¹Jᵀ + λ²I)⁻¹,   N = I − J#J

ẋ are the stacked gaze rows (with any feed-forward task's term), q̇ₙ every secondary task
folded into one joint velocity: argmin Σ wᵢ‖Aᵢq̇ − bᵢ‖² (for joint-selection rows alone:
their weighted average per joint; joints no task speaks for get 0). Bounds tasks have no
place in the paper's controller: they are refused (use qp) — except those that only hold
joints still (``holds``, e.g. blocking): a held joint's column is dropped (W⁻¹ᵢ = 0, and its
entry of q̇ₙ), so it gets exactly q̇ᵢ = 0 and the other joints do the task.
λ is zero while the smallest singular value σ of JW^(-1/2) is above ``singular_threshold`` ε and
grows as λ² = (1 − (σ/ε)²)·damping² below it (Maciejewski & Klein). No joint limits are enforced
— that is the paper's controller; the joint-limit retreat task is its way to stay away from them.
With ``scale_to_velocity_limits`` the whole q̇ is scaled down (direction kept) to the speed limits.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from qp_gaze.controllers.base import Controller, ControlResult, all_finite
from qp_gaze.errors import ConfigError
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


def nullspace_velocity_select(sel: list[TaskRows], nq: int) -> np.ndarray:
    """:func:`nullspace_velocity` for joint-selection rows (``rows.joints`` set): H is
    diagonal, so q̇ₙ = g / diag(H) per joint (0 where no task speaks)."""
    h = np.full(nq, 1e-12)
    g = np.zeros(nq)
    for r in sel:
        np.add.at(h, r.joints, r.weight)
        np.add.at(g, r.joints, r.weight * r.b)
    return g / h


def _lambda2(M: np.ndarray, J: np.ndarray, sqrt_winv: np.ndarray, damping: float,
             threshold: float) -> float:
    """λ² of :func:`weighted_pinv`: 0 unless σ_min(JW^(-1/2)) < threshold. σ_min² is the
    smallest eigenvalue of M = JW⁻¹Jᵀ, so a Cholesky factorisation of M − threshold²·I that
    succeeds proves σ_min > threshold without the SVD."""
    if threshold <= 0:
        return 0.0
    m = M.shape[0]
    shifted = M - (threshold * threshold) * np.eye(m)
    if lapack.dpotrf(shifted, lower=1, clean=0, overwrite_a=1)[1] == 0:
        return 0.0
    sigma_min = float(np.linalg.svd(J * sqrt_winv, compute_uv=False)[-1])
    if sigma_min < threshold:
        return (1.0 - (sigma_min / threshold) ** 2) * damping**2
    return 0.0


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
        bounded = [t.name for t in tasks.bounds if not getattr(t, "holds", False)]
        if bounded:
            raise ConfigError("", "controller.mode", f"pinv has no hard bounds; tasks "
                              f"{bounded} give bounds: use controller mode qp")
        self.damping = damping
        self.singular_threshold = singular_threshold
        self.scale_to_velocity_limits = scale_to_velocity_limits
        self.last_lambda = 0.0
        self._winv = 1.0 / self.W
        self._sqrt_winv = np.sqrt(self._winv)
        self._eye = np.eye(model.nq)

    def _held(self, state: TickState) -> np.ndarray | None:
        """The joints the bounds tasks hold still (a mask), or None."""
        if not self.tasks.bounds:
            return None
        n = self.model.nq
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        self.tasks.limit(self.model, state, lb, ub)
        held = (lb == 0.0) & (ub == 0.0)
        return held if held.any() else None

    def _solve(self, state: TickState) -> ControlResult:
        gaze = self.tasks.primary_rows(self.model, state)
        J, b = gaze.A, gaze.b
        m = J.shape[0]
        held = self._held(state)
        winv, sqrt_winv = self._winv, self._sqrt_winv
        if held is not None:  # a held joint's column out: J# gives it exactly 0
            winv = np.where(held, 0.0, winv)
            sqrt_winv = np.where(held, 0.0, sqrt_winv)
        JWi = J * winv
        M = JWi @ J.T
        lam2 = _lambda2(M, J, sqrt_winv, self.damping, self.singular_threshold)
        self.last_lambda = float(np.sqrt(lam2))
        if lam2 != 0.0:
            M = M + lam2 * np.eye(m)
        X, info = lapack.dgesv(M, JWi)[2:]
        if info != 0:  # singular M (possible only without damping): hold still, say why
            return ControlResult(np.zeros(self.model.nq),
                                 "fallback: singular gaze Jacobian (no damping); holding")
        Jp = X.T
        rows = self.tasks.secondary_rows(self.model, state)
        if rows:
            qdot_n = (nullspace_velocity_select(rows, self.model.nq)
                      if all(r.joints is not None for r in rows)
                      else nullspace_velocity(rows, self.model.nq))
            if held is not None:
                qdot_n[held] = 0.0
            qdot = Jp @ b + (self._eye - Jp @ J) @ qdot_n
        else:
            qdot = Jp @ b
        if self.scale_to_velocity_limits:
            ratio = float(np.max(np.abs(qdot) / self._v))
            if ratio > 1.0:
                qdot = qdot / ratio
        if not all_finite(qdot):
            return ControlResult(np.zeros(self.model.nq),
                                 "fallback: non-finite pseudoinverse; holding")
        return ControlResult(qdot, "solved")
