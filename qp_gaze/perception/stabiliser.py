"""Gaze stabilisation without vision: the last fixated world point, carried in the base frame by
the IMU alone (as iCub's stabiliser holds the gaze from its head IMU).

While the target is seen, :meth:`Stabiliser.reference` remembers the reference it passes on (the
point the controller fixates, in the base frame B). Once there is no visual target — perception
has lost it, or the behaviour was asked to ``stabilise`` — it stops listening to perception and
integrates that point's apparent motion in B from the IMU's twist (v, ω) (base frame, with the
IMU's noise, bias and latency as configured), the dead reckoning of a world-fixed point:

    ṙ_B = −v − ω × r_B,   per tick:  r_B ← exp(−[ω̄]ₓ·dt)·(r_B − v̄·dt/2) − v̄·dt/2   (Rodrigues)

with (v̄, ω̄) the mean of the tick's and the last tick's readings (the trapezoid: the readings
are at the ends of the interval, Euler on the newest one alone lags by half a tick, 0.08° on
the walking preset's trunk yaw).

— the integral of the VOR's feed-forward (:mod:`qp_gaze.tasks.vor`). The controller gets r_B
with ṙ = 0 (the VOR task adds the −v − ω × r of the tick; without the VOR the gaze task's kp
follows r_B). A gyro bias b turns the held point about the base at |b| rad/s: the gaze drifts by
|b|·T (0.5° over 10 s needs |b| ≤ 0.87 mrad/s); white gyro noise σ per reading at rate 1/dt
adds a random walk of σ·dt·√(T/dt) rad.
"""

from __future__ import annotations

import math

import numpy as np

#: statuses with no visual target: the stabiliser holds the last fixated point
NO_TARGET = ("lost", "stabilise")


def rotate(r: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """exp([φ]ₓ)·r: r [m] turned by the rotation vector φ [rad] (Rodrigues)."""
    a = float(np.linalg.norm(phi))
    if a < 1e-12:
        return r + np.cross(phi, r)
    k = phi / a
    return (r * math.cos(a) + np.cross(k, r) * math.sin(a)
            + k * float(k @ r) * (1.0 - math.cos(a)))


class Stabiliser:
    """Holds the last fixated point [m, base frame] from the IMU's twist when there is no
    visual target (see the module docstring): when asked (status ``stabilise``), and with
    ``hold_on_loss`` also when perception has lost the target. On a fixed base the twist is 0:
    the point stays where it was fixated."""

    def __init__(self, hold_on_loss: bool) -> None:
        self.hold_on_loss = hold_on_loss  # also when perception has lost the target (a moving
        # base; on a fixed base a lost target sends the head back to rest)
        self.point: np.ndarray | None = None  # the fixated point, base frame [m]
        self._twist: np.ndarray | None = None  # the last tick's

    def reference(self, status: str, r: np.ndarray, rdot: np.ndarray, twist: np.ndarray,
                  dt: float) -> tuple[np.ndarray, np.ndarray, str]:
        """(r, ṙ, status) for the controller this tick.

        Args:
            status: the behaviour's status (``lost`` or ``stabilise``: no visual target).
            r, rdot: the behaviour's reference [m, m/s] (base frame).
            twist: the IMU's (v [m/s], ω [rad/s]) in the base frame, as read this tick.
            dt: the time since the last tick [s].

        Returns:
            The input unchanged while there is a visual target (the point is remembered); with
            none (asked, or lost with ``hold_on_loss``) and a point fixated before, that
            point carried over the tick by the twist at its middle (the mean of this tick's
            and the last one's), ṙ = 0, status ``stabilised``; with none and nothing fixated
            yet, the input (``lost``: the loop returns to rest).
        """
        prev = self._twist if self._twist is not None else twist
        self._twist = twist
        if status not in NO_TARGET:
            self.point = r  # (r is not written afterwards)
            return r, rdot, status
        if self.point is None:
            return r, rdot, "lost"
        if not (self.hold_on_loss or status == "stabilise"):
            return r, rdot, status
        mid = 0.5 * (np.asarray(prev, float) + np.asarray(twist, float))
        half_v = 0.5 * dt * mid[:3]  # the translation split about the rotation (symmetric)
        new = rotate(self.point - half_v, -mid[3:] * dt) - half_v
        if np.isfinite(new).all():  # a non-finite reading: hold the point where it was
            self.point = new
        return self.point.copy(), np.zeros(3), "stabilised"
