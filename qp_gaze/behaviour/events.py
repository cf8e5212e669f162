"""Motion events, detected once a tick from what the loop knows (the ``events:`` section).

Each event is a dict ``{"t": t [s], "event": name, …details}``:

- ``motion_onset`` (``error_deg``): idle, and the gaze error exceeds ``onset_deg`` or a head
  joint moves faster than ``onset_speed_rad_s``;
- ``motion_done`` (``error_deg``, ``duration_s`` since the onset): moving, and for
  ``done_hold_s`` the gaze error stayed ≤ ``done_deg`` and every head joint slower than
  ``done_speed_rad_s``;
- ``target_lost`` (``status``: held / predicted / lost) when perception stops seeing the
  target, ``target_reacquired`` (``lost_for_s``) when it sees it again;
- ``joint_limit`` (``joint``, ``side``: lower / upper, ``q``): a head joint comes within
  ``limit_margin_rad`` of a limit (again only after it has left by twice the margin);
- ``fallback`` (``status``): the controller sent its safe fallback (once per episode).

The saccade generator adds ``saccade_onset`` / ``saccade_done``, the behaviour layer
``command``, ``blocked``, ``released``. The gaze error is that of :mod:`gaze_state` — the
largest angle between an eye's optical axis and its line to the target it is asked to look at.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from qp_gaze.config import EventsConfig
from qp_gaze.model import HeadModel

SEEN = ("seen", "truth")


class EventDetector:
    def __init__(self, cfg: EventsConfig, model: HeadModel) -> None:
        self.cfg = cfg
        self.model = model
        self.moving = False
        self._onset_t = 0.0
        self._calm_since: float | None = None
        self._lost_since: float | None = None
        self._in_fallback = False
        self._at_limit = [False] * model.n_joints  # per head joint: within the margin

    def update(self, t: float, q: np.ndarray, qdot: np.ndarray, error_deg: float,
               est_status: str, ctrl_status: str) -> list[dict]:
        """The events of the tick at t (q the state, qdot the command sent)."""
        c, m, n = self.cfg, self.model, self.model.n_joints
        out: list[dict] = []
        speed, nearest = _speed_and_margin(q, qdot, n, m.lower, m.upper)
        err = error_deg if math.isfinite(error_deg) else 180.0
        if not self.moving:
            if err > c.onset_deg or speed > c.onset_speed_rad_s:
                self.moving, self._onset_t, self._calm_since = True, t, None
                out.append({"t": t, "event": "motion_onset", "error_deg": err})
        else:
            if err <= c.done_deg and speed <= c.done_speed_rad_s:
                if self._calm_since is None:
                    self._calm_since = t
                if t - self._calm_since >= c.done_hold_s - 1e-9:
                    self.moving = False
                    out.append({"t": t, "event": "motion_done", "error_deg": err,
                                "duration_s": t - self._onset_t})
            else:
                self._calm_since = None
        if est_status in SEEN:
            if self._lost_since is not None:
                out.append({"t": t, "event": "target_reacquired",
                            "lost_for_s": t - self._lost_since})
                self._lost_since = None
        elif self._lost_since is None:
            self._lost_since = t
            out.append({"t": t, "event": "target_lost", "status": est_status})
        fb = ctrl_status.startswith("fallback")
        if fb and not self._in_fallback:
            out.append({"t": t, "event": "fallback", "status": ctrl_status})
        self._in_fallback = fb
        margin = c.limit_margin_rad
        if nearest > margin and not any(self._at_limit):
            return out  # the usual case: no joint near a limit, none to re-arm
        lo, hi = q[:n] - m.lower[:n], m.upper[:n] - q[:n]
        for i in range(n):
            near = min(lo[i], hi[i])
            if not self._at_limit[i] and near <= margin:
                self._at_limit[i] = True
                out.append({"t": t, "event": "joint_limit", "joint": m.names[i],
                            "side": "lower" if lo[i] <= hi[i] else "upper", "q": float(q[i])})
            elif self._at_limit[i] and near > 2.0 * margin:
                self._at_limit[i] = False
        return out

    def restart(self, t: float) -> None:
        """A new command: the motion it starts counts from now (done needs a fresh calm)."""
        self._calm_since = None
        if self.moving:
            self._onset_t = t


@njit(cache=True)
def _speed_and_margin(q: np.ndarray, qdot: np.ndarray, n: int, lower: np.ndarray,
                      upper: np.ndarray) -> tuple[float, float]:
    """(max_j |q̇_j| [rad/s], min_j min(q_j − lower_j, upper_j − q_j) [rad]) over the head
    joints j < n — (0, inf) without any; NaN where an entry is NaN (as numpy's max and min)."""
    speed, nearest = 0.0, math.inf
    for j in range(n):
        a = abs(qdot[j])
        if a > speed or a != a:  # a NaN, once in, stays (no comparison with it is true)
            speed = a
        lo, hi = q[j] - lower[j], upper[j] - q[j]
        d = math.nan if lo != lo or hi != hi else min(lo, hi)
        if d < nearest or d != d:
            nearest = d
    return speed, nearest
