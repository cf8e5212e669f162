"""The velocity bounds every controller honours, and the loop's safety layer, compiled.

    lb = clip((q_lo − q)/dt, −v, v),   ub = clip((q_hi − q)/dt, −v, v)

are the bounds on q̇ that keep q + q̇·dt inside the position limits and |q̇| ≤ v (if q is already
outside a limit, they pull back at no more than v; lb ≤ ub always). The safety layer clips any
controller's command into them and counts, on the way, the entries of q + q̇·dt that the command
would have put further beyond a limit than q already is (more than ``tol``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def velocity_bounds(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray,
                    dt: float, lb: np.ndarray, ub: np.ndarray) -> None:
    """lb, ub ← the bounds above, for q [rad or m], limits, v [rad/s or m/s] and dt [s]."""
    for i in range(q.shape[0]):
        lb[i] = min(max((lower[i] - q[i]) / dt, -vmax[i]), vmax[i])
        ub[i] = min(max((upper[i] - q[i]) / dt, -vmax[i]), vmax[i])


@njit(cache=True)
def _beyond(q: float, lo: float, hi: float) -> float:
    return max(lo - q, q - hi)


@njit(cache=True)
def safety_layer(q: np.ndarray, qdot: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 vmax: np.ndarray, dt: float, n_joints: int, tol: float, lb: np.ndarray,
                 ub: np.ndarray, out: np.ndarray) -> tuple[bool, int, int, float]:
    """out ← qdot clipped into the bounds (zeros if qdot is not finite); lb, ub ← the bounds.

    Returns (qdot finite, entries qdot would have pushed beyond a limit, entries the clipped
    command still pushes beyond one — 0 by construction, counted as a check —, the largest
    excess of a head joint beyond its limit [rad or m], negative when inside)."""
    n = q.shape[0]
    finite = True
    for i in range(n):
        finite = finite and math.isfinite(qdot[i])
    velocity_bounds(q, lower, upper, vmax, dt, lb, ub)
    asked, sent = 0, 0
    overshoot = -math.inf
    for i in range(n):
        beyond = _beyond(q[i], lower[i], upper[i])
        if i < n_joints:
            overshoot = max(overshoot, beyond)
        excess = max(beyond, 0.0) + tol
        v = qdot[i] if finite else 0.0
        if _beyond(q[i] + v * dt, lower[i], upper[i]) > excess:
            asked += 1
        v = min(max(v, lb[i]), ub[i])
        if _beyond(q[i] + v * dt, lower[i], upper[i]) > excess:
            sent += 1
        out[i] = v
    return finite, asked, sent, overshoot
