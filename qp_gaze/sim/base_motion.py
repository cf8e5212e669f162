"""A moving body under the head: the base's prescribed motion (the ``base_motion:`` section).

The robot's root body (``base_link``, welded to the world in the robot files) gets six driven
joints in the MuJoCo scene (:class:`~qp_gaze.sim.mujoco.MujocoSim`): slides along the world's
x, y, z, then hinges yaw (z), pitch (y), roll (x) about the base origin, so the base pose is

    p_wb = (x, y, z),   R_wb = Rz(yaw)·Ry(pitch)·Rx(roll).

Each coordinate follows a sum of sinusoids ``A·sin(2π·f·t + φ)`` [m or rad]. The ``walking``
preset is a walking-like gait at step frequency f_s (two steps a stride): lateral sway y and
roll at the stride frequency f_s/2, vertical bob z at f_s, a yaw oscillation of the trunk at
f_s/2 (a quarter period ahead of the sway).

**The servos on an accelerating base.** The robot files compensate gravity (``gravcomp`` on
every body: the scene then runs without gravity). In the base frame a linear acceleration a of
the base is indistinguishable from gravity (the IMU's accelerometer reads g − a, the specific
force), so a head whose gravity compensation works from the specific force also cancels it:
with ``compensate_acceleration`` the sim adds to the head's joints the generalised force
(M·a_b)_h, the mass matrix's coupling of the base's linear acceleration into them. Without it
the bob's inertial load sags the pitch servos (eye tilt: 4 N·m/rad) by ≈ 10⁻⁴ rad — 1 px of
the narrow camera, the walking preset's residual error with the VOR. The base's angular
acceleration is not compensated (no gravity-like term gives it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from qp_gaze.config import BaseMotionConfig

AXES = ("x", "y", "z", "yaw", "pitch", "roll")  # the base joints' order (slides, then hinges)
JOINTS = tuple(f"base_{a}" for a in AXES)  # their names in the MuJoCo scene


@dataclass(frozen=True)
class Sinusoid:
    axis: str
    amplitude: float  # [m or rad]
    frequency_hz: float
    phase_rad: float


class BaseMotion:
    """The base coordinates (x, y, z [m], yaw, pitch, roll [rad]) as functions of time."""

    def __init__(self, terms: list[Sinusoid], compensate_acceleration: bool = False) -> None:
        self.compensate_acceleration = bool(compensate_acceleration)
        for s in terms:
            if s.axis not in AXES:
                raise ValueError(f"base motion axis {s.axis!r} is not one of {list(AXES)}")
        self.terms = [s for s in terms if s.amplitude != 0.0]
        self._axis = np.array([AXES.index(s.axis) for s in self.terms], dtype=int)
        self._a = np.array([s.amplitude for s in self.terms], dtype=float)
        self._w = np.array([2.0 * math.pi * s.frequency_hz for s in self.terms], dtype=float)
        self._phi = np.array([s.phase_rad for s in self.terms], dtype=float)

    @classmethod
    def from_config(cls, cfg: BaseMotionConfig) -> BaseMotion | None:
        """None for ``kind: fixed`` (the base stays welded to the world)."""
        if cfg.kind == "fixed":
            return None
        comp = cfg.compensate_acceleration
        if cfg.kind == "sinusoids":
            return cls([Sinusoid(a, s.amplitude, s.frequency_hz, s.phase_rad)
                        for a, s in cfg.axes.items()], comp)
        w = cfg.walking
        stride = 0.5 * w.step_hz
        return cls([Sinusoid("y", w.sway_m, stride, 0.0),
                    Sinusoid("roll", w.roll_rad, stride, 0.0),
                    Sinusoid("z", w.bob_m, w.step_hz, 0.0),
                    Sinusoid("yaw", w.yaw_rad, stride, 0.5 * math.pi)], comp)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈) of the six base coordinates at time t [s]."""
        arg = self._w * t + self._phi
        s, c = np.sin(arg), np.cos(arg)
        q, qd, qdd = np.zeros(6), np.zeros(6), np.zeros(6)
        np.add.at(q, self._axis, self._a * s)
        np.add.at(qd, self._axis, self._a * self._w * c)
        np.add.at(qdd, self._axis, -self._a * self._w ** 2 * s)
        return q, qd, qdd
