"""Kinematic simulation: q_head += q̇·dt, stopped at the joint limits (no physics).

Works for any robot the YAML names. The joints hit their stops like a real head would, so a
controller that ignores the limits shows it (the commanded q beyond the limit is counted by the
loop as a violation; the simulated q stays on the stop).
"""

from __future__ import annotations

import numpy as np


class KinematicSim:
    """Args:
    lower, upper: position limits of the head joints [rad or m].
    """

    def __init__(self, joint_names: list[str], lower: np.ndarray, upper: np.ndarray) -> None:
        self.joint_names = list(joint_names)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self.q = np.zeros(len(joint_names))
        self.time = 0.0
        self.target = np.zeros(3)

    def reset(self, q: np.ndarray) -> None:
        self.q = np.clip(np.asarray(q, float), self.lower, self.upper)
        self.time = 0.0

    def set_target(self, r: np.ndarray) -> None:
        self.target = np.asarray(r, float)

    def step(self, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Advance by dt [s] at joint velocities qdot; returns the new q."""
        self.q = np.clip(self.q + np.asarray(qdot) * dt, self.lower, self.upper)
        self.time += dt
        return self.q.copy()
