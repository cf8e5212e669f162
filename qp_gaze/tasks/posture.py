"""Posture regularisation: every head joint drifts back to the rest pose.

    q̇ᵢ = gain·(q_rest,i − q_i)  for the head joints (virtual lengths are left free).

With a small weight it only decides what the other tasks leave open.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import SelectionTask, TickState


class PostureTask(SelectionTask):
    """Args:
    weight: weight (small: it is a tie-breaker).
    gain: [1/s].
    """

    name = "posture"

    def __init__(self, weight: float, gain: float) -> None:
        self.weight = weight
        self.gain = gain
        self._cache: tuple[HeadModel, np.ndarray] | None = None

    def select(self, model: HeadModel, state: TickState
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
        if self.weight <= 0:
            return None
        n = model.n_joints
        if self._cache is None or self._cache[0] is not model:
            self._cache = (model, np.arange(n))
        b = self.gain * (model.rest[:n] - state.q[:n])
        return self._cache[1], b, self.weight
