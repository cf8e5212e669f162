"""Posture regularisation: every head joint drifts back to the rest pose.

    q̇ᵢ = gain·(q_rest,i − q_i)  for the head joints (virtual lengths are left free).

With a small weight it only decides what the other tasks leave open.
"""

from __future__ import annotations

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import Task, TaskRows, TickState, selection


class PostureTask(Task):
    """Args:
    weight: weight (small: it is a tie-breaker).
    gain: [1/s].
    """

    name = "posture"

    def __init__(self, weight: float, gain: float) -> None:
        self.weight = weight
        self.gain = gain

    def rows(self, model: HeadModel, state: TickState) -> TaskRows | None:
        if self.weight <= 0:
            return None
        n = model.n_joints
        b = self.gain * (model.rest[:n] - state.q[:n])
        return TaskRows(selection(model, list(range(n))), b, self.weight)
