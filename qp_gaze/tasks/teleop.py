"""Neck teleoperation (the paper's Wiimote): commanded null-space velocities for some joints.

    q̇ⱼ = vⱼ [rad/s] for each teleoperated joint j; :meth:`set_velocity` changes v live.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import SelectionTask, TickState


class TeleopTask(SelectionTask):
    """Args:
    weight: weight as a secondary task.
    joints: the teleoperated joints (the three neck joints for the paper's experiment).
    velocity_rad_s: commanded velocity per joint [rad/s].
    """

    name = "teleop"

    def __init__(self, weight: float, joints: list[str], velocity_rad_s: list[float]) -> None:
        if len(joints) != len(velocity_rad_s):
            raise ValueError("teleop: one velocity per joint")
        self.weight = weight
        self.joints = list(joints)
        self.velocity_rad_s = np.array(velocity_rad_s, dtype=float)
        self._cache: tuple[HeadModel, np.ndarray] | None = None

    def set_velocity(self, velocity_rad_s: list[float] | np.ndarray) -> None:
        v = np.asarray(velocity_rad_s, dtype=float)
        if v.shape != (len(self.joints),) or not np.all(np.isfinite(v)):
            raise ValueError(f"teleop velocity needs {len(self.joints)} finite values, got {v}")
        self.velocity_rad_s = v

    def select(self, model: HeadModel, state: TickState
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
        if self.weight <= 0 or not self.joints or not np.any(self.velocity_rad_s):
            return None
        if self._cache is None or self._cache[0] is not model:
            self._cache = (model, np.array([model.index(j) for j in self.joints], dtype=int))
        return self._cache[1], self.velocity_rad_s.copy(), self.weight
