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

F, Q, H and the initial P all act alike on the three axes (they are 2 × 2 blocks ⊗ I₃), so P
stays P₂ ⊗ I₃ and the filter is three scalar constant-velocity filters sharing one 2 × 2
covariance P₂ = [[p_rr, p_rv], [p_rv, p_vv]]: the code propagates P₂ in scalars (the same
equations, a few µs instead of 6 × 6 matrix products); :attr:`TargetFilter.covariance` gives
P₂ ⊗ I₃.
"""

from __future__ import annotations

import numpy as np

_I3 = np.eye(3)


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
        self.r = np.zeros(3)  # position [m]
        self.v = np.zeros(3)  # velocity [m/s]
        self._p = (1.0, 0.0, 1.0)  # P₂ = [[p_rr, p_rv], [p_rv, p_vv]]
        self.t: float | None = None

    @property
    def initialised(self) -> bool:
        return self.t is not None

    @property
    def x(self) -> np.ndarray:
        """The state [r, ṙ] (6,) [m, m/s]."""
        return np.concatenate([self.r, self.v])

    @property
    def covariance(self) -> np.ndarray:
        """The state covariance (6 × 6) = P₂ ⊗ I₃."""
        prr, prv, pvv = self._p
        return np.kron(np.array([[prr, prv], [prv, pvv]]), _I3)

    def predict(self, t: float) -> None:
        """Propagate state and covariance to time t [s] (≥ the filter's time)."""
        if self.t is None:
            return
        tau = float(t) - self.t
        if tau < -1e-12:
            raise ValueError(f"predict to t = {t} s, before the filter's time {self.t} s")
        if tau <= 0.0:
            return
        # x ← F x;  P₂ ← F₂ P₂ F₂ᵀ + Q₂, F₂ = [[1, τ], [0, 1]], Q₂ = σ_a²[[τ⁴/4, τ³/2], [τ³/2, τ²]]
        self.r = self.r + tau * self.v
        q = self.accel_sigma_m_s2**2
        prr, prv, pvv = self._p
        self._p = (prr + 2.0 * tau * prv + tau * tau * pvv + q * tau**4 / 4.0,
                   prv + tau * pvv + q * tau**3 / 2.0,
                   pvv + q * tau * tau)
        self.t = float(t)

    def update(self, t: float, r_meas: np.ndarray) -> None:
        """Fuse a measured position r_meas [m] taken at time t [s]."""
        z = np.asarray(r_meas, float).reshape(3)
        if not np.isfinite(z).all():
            raise ValueError(f"non-finite measurement {z}")
        rm = self.meas_sigma_m**2
        if self.t is None:
            self.r, self.v = z.copy(), np.zeros(3)
            self._p = (rm, 0.0, self.init_velocity_sigma_m_s**2)
            self.t = float(t)
            return
        self.predict(t)
        prr, prv, pvv = self._p
        s = prr + rm  # S = H P Hᵀ + σ_m²
        kr, kv = prr / s, prv / s  # K = P Hᵀ S⁻¹
        innovation = z - self.r
        self.r = self.r + kr * innovation
        self.v = self.v + kv * innovation
        # Joseph form: P ← A P Aᵀ + K σ_m² Kᵀ with A = I − K H = [[1 − k_r, 0], [−k_v, 1]]
        a = 1.0 - kr
        self._p = (a * a * prr + kr * kr * rm,
                   a * (prv - kv * prr) + kr * kv * rm,
                   pvv - 2.0 * kv * prv + kv * kv * prr + kv * kv * rm)

    def estimate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(r, ṙ) extrapolated to time t [s] at constant velocity; the filter is unchanged.

        Raises:
            RuntimeError: before the first measurement.
        """
        if self.t is None:
            raise RuntimeError("TargetFilter.estimate before the first update")
        return self.r + (float(t) - self.t) * self.v, self.v.copy()
