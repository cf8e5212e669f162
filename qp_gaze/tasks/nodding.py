"""Nodding (paper, III-B): the neck pitch follows A·sin(ωt).

    q̇ₙ,pitch = Kₙ·(A·sin(ωt) − q_pitch),   q̇ₙ,i = 0 for every other joint,  ω = 2π·f.

``mode`` says who applies it:
- ``secondary``: the controller gets it as a lower-priority task (null space / soft or strict);
- ``disturbance``: the simulation drives the joint with it and the controller is not told;
- ``off``: nobody.
"""

from __future__ import annotations

import math

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import SelectionTask, TickState


class NoddingTask(SelectionTask):
    """Args:
    mode: ``off`` | ``secondary`` | ``disturbance``.
    joint: the joint that nods (the neck pitch).
    amplitude_rad: A [rad].
    frequency_hz: f [Hz].
    kn: tracking gain Kₙ [1/s].
    weight: weight as a secondary task.
    """

    name = "nodding"

    def __init__(self, mode: str, joint: str, amplitude_rad: float, frequency_hz: float,
                 kn: float, weight: float) -> None:
        self.mode = mode
        self.joint = joint
        self.amplitude_rad = amplitude_rad
        self.frequency_hz = frequency_hz
        self.kn = kn
        self.weight = weight
        self._cache: tuple[HeadModel, np.ndarray] | None = None

    def reference(self, t: float) -> float:
        """A·sin(ωt) [rad]."""
        return self.amplitude_rad * math.sin(2.0 * math.pi * self.frequency_hz * t)

    def velocity(self, q_joint: float, t: float) -> float:
        """Kₙ·(A·sin(ωt) − q) [rad/s]."""
        return self.kn * (self.reference(t) - q_joint)

    def select(self, model: HeadModel, state: TickState
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
        if self.mode != "secondary":
            return None
        if self._cache is None or self._cache[0] is not model:
            self._cache = (model, np.array([model.index(self.joint)]))
        idx = self._cache[1]
        i = int(idx[0])
        return idx, np.array([self.velocity(state.q[i], state.t)]), self.weight
