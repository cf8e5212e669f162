"""Joint-limit retreat (paper, III-C), as a secondary task.

For each joint, with centre c and half range h of its limits [q_lo, q_hi]:

    q̇ₙ,i = 0                              while |q_i − c| < threshold·h
    q̇ₙ,i = −Kₐ·(q_i − q_thr,i)            beyond, q_thr,i = c ± threshold·h (the side q is on)

The paper prints −Kₐ·(q − q_lim) for symmetric limits (c = 0, threshold 0.9); taken literally that
pushes *towards* the limit (q − q_lim < 0 inside it), so we retreat to where the rule switches
on, which is what its text describes ("the null space velocity retracts the head away from the
limits"). Virtual lengths get no retreat: their limits are hard in the QP.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import SelectionTask, TickState


class JointLimitTask(SelectionTask):
    """Args:
    enabled: whether the task gives rows at all.
    weight: weight as a secondary task.
    ka: retreat gain Kₐ [1/s].
    threshold: fraction of the half range where retreat starts (paper: 0.9).
    """

    name = "joint_limits"

    def __init__(self, enabled: bool, weight: float, ka: float, threshold: float) -> None:
        self.enabled = enabled
        self.weight = weight
        self.ka = ka
        self.threshold = threshold

    def velocity(self, model: HeadModel, q: np.ndarray) -> np.ndarray:
        """The retreat velocity for every head joint (zeros where inactive) [rad/s]."""
        n = model.n_joints
        c = 0.5 * (model.lower[:n] + model.upper[:n])
        h = 0.5 * (model.upper[:n] - model.lower[:n])
        d = q[:n] - c
        q_thr = c + np.sign(d) * self.threshold * h
        return np.where(np.abs(d) >= self.threshold * h, -self.ka * (q[:n] - q_thr), 0.0)

    def select(self, model: HeadModel, state: TickState
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
        if not self.enabled:
            return None
        v = self.velocity(model, state.q)
        active = np.flatnonzero(v)
        if active.size == 0:
            return None
        return active, v[active], self.weight
