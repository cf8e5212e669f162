"""The velocity bounds every controller honours, and the loop's safety layer, compiled.

    lb = max(clip((q_lo − q)/dt, −v, v), −v_brake(q − q_lo − s)),
    ub = min(clip((q_hi − q)/dt, −v, v),  v_brake(q_hi − q − s))

are the bounds on q̇ that keep q + q̇·dt inside the position limits, |q̇| ≤ v, and the joint able
to stop a stop margin s before each limit (the model's ``stop_margin``: ``limits.stop_margin_rad``,
or the robot file's ``servo_deflection_rad`` where larger — room for what the other joints'
motion pushes a servo standing at its limit, their coupling torque over its stiffness; qp's soak
overshoot 0.48 → 0.18 mrad with 2 mrad, placo's 1.4 → 0.22 mrad with the deflection).
The braking bound: a servo that decelerates at most at a [rad/s²] and takes up a velocity
change τ_s [s] late (its response lag), commanded q̇ for one tick dt, travels v·τ + v²/(2a)
before it stands still (τ = dt + τ_s); inside a margin m to the limit that is ≤ m for

    v_brake(m) = √((a·τ)² + 2·a·m) − a·τ        (≈ √(2·a·m) far from the limit, ≤ m/τ near it)

(a = inf: no braking bound, the virtual lengths). If q is already outside a limit (pushed there
by a disturbance, a servo overshoot), the bounds pull back at no more than v; lb ≤ ub always.
The safety layer clips any controller's command into them; :func:`count_beyond` counts the
entries of q + q̇·dt that a command would put further beyond a limit than q already is (more
than a tolerance).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def braking_speed(margin: float, decel: float, tau: float) -> float:
    """v_brake(margin) above [rad/s or m/s]: the fastest approach to a limit ``margin`` away
    [rad or m] that a servo decelerating at ``decel`` with lag ``tau`` [s] stops inside it."""
    if margin <= 0.0:
        return 0.0
    if not decel < math.inf:
        return math.inf
    at = decel * tau
    return math.sqrt(at * at + 2.0 * decel * margin) - at


@njit(cache=True)
def velocity_bounds(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray,
                    amax: np.ndarray, lag: np.ndarray, stop: np.ndarray, dt: float,
                    lb: np.ndarray, ub: np.ndarray) -> None:
    """lb, ub ← the bounds above, for q [rad or m], limits, v [rad/s or m/s], a [rad/s² or
    m/s²], servo lags [s], stop margins [rad or m] and dt [s]."""
    for i in range(q.shape[0]):
        lo = min(max((lower[i] - q[i]) / dt, -vmax[i]), vmax[i])
        hi = min(max((upper[i] - q[i]) / dt, -vmax[i]), vmax[i])
        tau = dt + lag[i]
        lo = max(lo, -braking_speed(q[i] - lower[i] - stop[i], amax[i], tau))
        hi = min(hi, braking_speed(upper[i] - q[i] - stop[i], amax[i], tau))
        lb[i] = min(lo, hi)  # beyond one limit, the other's braking bound does not bind
        ub[i] = hi


@njit(cache=True)
def window(prev: float, amax: float, dt: float, lo: float, hi: float) -> tuple[float, float]:
    """[prev − a·dt, prev + a·dt] clipped into [lo, hi]: the command may change by at most
    a·dt a tick from the previous one, ``prev`` [rad/s or m/s] (a servo whose set-point runs
    ahead of a joint it cannot accelerate as fast winds up, and the joint then overshoots its
    command, its speed limit and the braking bound), unless the position and braking bounds
    [lo, hi] need more — they win (the window is clipped into them, so lo ≤ hi stays).
    a = inf or prev not finite (no previous command): no window."""
    if not (amax < math.inf and math.isfinite(prev)):
        return lo, hi
    step = amax * dt
    return min(max(prev - step, lo), hi), min(max(prev + step, lo), hi)


@njit(cache=True)
def rate_window(prev: np.ndarray, amax: np.ndarray, dt: float, lb: np.ndarray,
                ub: np.ndarray) -> None:
    """lb, ub ← :func:`window` of each entry around the previous command ``prev``."""
    for i in range(lb.shape[0]):
        lb[i], ub[i] = window(prev[i], amax[i], dt, lb[i], ub[i])


@njit(cache=True)
def _beyond(q: float, lo: float, hi: float) -> float:
    return max(lo - q, q - hi)


@njit(cache=True)
def count_beyond(q: np.ndarray, qdot: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 dt: float, tol: float) -> int:
    """Entries of q + q̇·dt beyond a limit by more than ``tol`` [rad or m] — or, for an entry
    already beyond one, any further out than it is (pulling back is not a violation)."""
    n = 0
    for i in range(qdot.shape[0]):
        excess = max(_beyond(q[i], lower[i], upper[i]), 0.0) + tol
        if _beyond(q[i] + qdot[i] * dt, lower[i], upper[i]) > excess:
            n += 1
    return n


@njit(cache=True)
def count_outside(q: np.ndarray, qdot: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  vmax: np.ndarray, amax: np.ndarray, lag: np.ndarray, stop: np.ndarray,
                  dt: float, tol: float, lb: np.ndarray, ub: np.ndarray) -> int:
    """Entries of q̇ outside the bounds of :func:`velocity_bounds` (speed, position one tick
    ahead, braking to the stop margin; not the rate window) by more than ``tol`` [rad/s or
    m/s]: what a command *asks* that no controller may be given; lb, ub ← those bounds."""
    velocity_bounds(q, lower, upper, vmax, amax, lag, stop, dt, lb, ub)
    n = 0
    for i in range(qdot.shape[0]):
        if qdot[i] < lb[i] - tol or qdot[i] > ub[i] + tol:
            n += 1
    return n


@njit(cache=True)
def safety_layer(q: np.ndarray, qdot: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 vmax: np.ndarray, amax: np.ndarray, lag: np.ndarray, stop: np.ndarray,
                 dt: float, n_joints: int, prev: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                 out: np.ndarray) -> tuple[bool, float, int]:
    """out ← qdot clipped into the bounds and the rate window around the previous command
    ``prev`` (:func:`window`; zeros, inside them, if qdot is not finite); lb, ub ← them.
    ``prev`` may be ``out`` itself (it is read before out is written).

    Returns (qdot finite, the largest excess of a head joint beyond its limit [rad or m],
    negative when inside, the entries the rate window changed: inside the velocity, position
    and braking bounds but too far from the previous command). What a command asked outside the
    bounds (:func:`count_outside`, on the controller's raw answer) and what was sent beyond a
    limit (:func:`count_beyond`, on the array that goes to the robot) are counted by the
    caller."""
    n = q.shape[0]
    finite = True
    for i in range(n):
        finite = finite and math.isfinite(qdot[i])
    velocity_bounds(q, lower, upper, vmax, amax, lag, stop, dt, lb, ub)
    overshoot = -math.inf
    limited = 0
    for i in range(n):
        if i < n_joints:
            overshoot = max(overshoot, _beyond(q[i], lower[i], upper[i]))
        v = min(max(qdot[i] if finite else 0.0, lb[i]), ub[i])
        # prev[i] is read before out[i] is written (prev may be out)
        lb[i], ub[i] = window(prev[i], amax[i], dt, lb[i], ub[i])
        w = min(max(v, lb[i]), ub[i])
        if w != v:
            limited += 1
        out[i] = w
    return finite, overshoot, limited
