"""Constant-velocity Kalman filter on the triangulated target position.

State x = [r, ṙ] ∈ R⁶ (world frame, [m] and [m/s]); measurement z = r + ν, ν ~ N(0, σ_m² I₃).
Between times the target moves with a piecewise-constant white acceleration a ~ N(0, σ_a² I₃)
(the "discrete white noise acceleration" model): over a step τ [s]

    F(τ) = [[I, τI], [0, I]],      Q(τ) = σ_a² · [[τ⁴/4 I, τ³/2 I], [τ³/2 I, τ² I]],

    predict:  x ← F x,   P ← F P Fᵀ + Q
    update:   K = P Hᵀ (H P Hᵀ + σ_m² I)⁻¹,  x ← x + K (z − H x),
              P ← (I − K H) P (I − K H)ᵀ + K σ_m² Kᵀ  (Joseph form),  H = [I 0].

The first measurement initialises r = z, ṙ = 0 with P = diag(σ_m² I, σ_v0² I), σ_v0 =
``init_velocity_sigma_m_s`` (large: the second measurement then sets ṙ ≈ Δr/Δt).
"""

from __future__ import annotations

import numpy as np

_I3 = np.eye(3)
_H = np.hstack([_I3, np.zeros((3, 3))])


def _transition(tau: float) -> np.ndarray:
    F = np.eye(6)
    F[:3, 3:] = tau * _I3
    return F


class TargetFilter:
    """Args:
    accel_sigma_m_s2: σ_a, process noise (white acceleration) [m/s²].
    meas_sigma_m: σ_m, noise of a triangulated point per axis [m].
    init_velocity_sigma_m_s: σ_v0, velocity uncertainty at the first measurement [m/s].
    """

    def __init__(
        self,
        accel_sigma_m_s2: float,
        meas_sigma_m: float,
        init_velocity_sigma_m_s: float = 10.0,
    ) -> None:
        if not (accel_sigma_m_s2 > 0 and meas_sigma_m > 0 and init_velocity_sigma_m_s > 0):
            raise ValueError("filter sigmas must be positive")
        self.accel_sigma_m_s2 = float(accel_sigma_m_s2)
        self.meas_sigma_m = float(meas_sigma_m)
        self.init_velocity_sigma_m_s = float(init_velocity_sigma_m_s)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next :meth:`update` initialises the state."""
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.t: float | None = None

    @property
    def initialised(self) -> bool:
        return self.t is not None

    def _process_noise(self, tau: float) -> np.ndarray:
        q = self.accel_sigma_m_s2**2
        Q = np.zeros((6, 6))
        Q[:3, :3] = q * tau**4 / 4.0 * _I3
        Q[:3, 3:] = Q[3:, :3] = q * tau**3 / 2.0 * _I3
        Q[3:, 3:] = q * tau**2 * _I3
        return Q

    def predict(self, t: float) -> None:
        """Propagate state and covariance to time t [s] (≥ the filter's time)."""
        if self.t is None:
            return
        tau = float(t) - self.t
        if tau < -1e-12:
            raise ValueError(f"predict to t = {t} s, before the filter's time {self.t} s")
        if tau <= 0.0:
            return
        F = _transition(tau)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + self._process_noise(tau)
        self.t = float(t)

    def update(self, t: float, r_meas: np.ndarray) -> None:
        """Fuse a measured position r_meas [m] taken at time t [s]."""
        z = np.asarray(r_meas, float).reshape(3)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"non-finite measurement {z}")
        Rm = self.meas_sigma_m**2 * _I3
        if self.t is None:
            self.x = np.concatenate([z, np.zeros(3)])
            self.P = np.zeros((6, 6))
            self.P[:3, :3] = Rm
            self.P[3:, 3:] = self.init_velocity_sigma_m_s**2 * _I3
            self.t = float(t)
            return
        self.predict(t)
        S = _H @ self.P @ _H.T + Rm
        K = np.linalg.solve(S, _H @ self.P).T  # P Hᵀ S⁻¹ (S, P symmetric)
        self.x = self.x + K @ (z - _H @ self.x)
        A = np.eye(6) - K @ _H
        self.P = A @ self.P @ A.T + K @ Rm @ K.T

    def estimate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(r, ṙ) extrapolated to time t [s] at constant velocity; the filter is unchanged.

        Raises:
            RuntimeError: before the first measurement.
        """
        if self.t is None:
            raise RuntimeError("TargetFilter.estimate before the first update")
        r, v = self.x[:3], self.x[3:]
        return r + (float(t) - self.t) * v, v.copy()
