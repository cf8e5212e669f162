"""The one controller interface: (q, r, ṙ, t) → q̇ and a status.

Every controller sees the same :class:`HeadModel` and :class:`TaskSet`, and honours the same hard
bounds on q̇ (:meth:`Controller.velocity_bounds`): the velocity limits, the position limits one
tick ahead, q + q̇·dt ∈ [q_lo, q_hi] (virtual lengths included), and the braking distance to each
limit (:mod:`qp_gaze.kernels.safety`).

A :class:`ControlResult` carries the command (inside the bounds for qp and placo) and the solver's
raw answer before any clipping, ``raw_qdot``: what the loop counts as "asked past a limit".
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from qp_gaze.kernels.safety import rate_window, velocity_bounds
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskSet, TickState


@dataclass(slots=True)
class ControlResult:
    """Joint velocities [rad/s, m/s for virtual lengths] and how they were found."""

    qdot: np.ndarray
    status: str  # "solved", or why a fallback was used
    iterations: int = 0
    solve_time_s: float = 0.0
    # the solver's own answer before the controller clipped it into the bounds (None: qdot
    # itself, nothing was clipped)
    raw_qdot: np.ndarray | None = None

    @property
    def asked(self) -> np.ndarray:
        """What the controller's solver asked for: ``raw_qdot``, or ``qdot`` if not clipped."""
        return self.qdot if self.raw_qdot is None else self.raw_qdot

    @property
    def ok(self) -> bool:
        return self.status == "solved"


class Controller(ABC):
    """Base of pinv, qp and placo.

    Args:
        model: the head with its virtual links.
        tasks: primary and secondary tasks.
        dt: control period [s].
        joint_weights: diagonal of W (one per entry of q; 1 = neutral).
    """

    name = "controller"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None) -> None:
        self.model = model
        self.tasks = tasks
        self.dt = float(dt)
        self.W = np.ones(model.nq) if joint_weights is None else np.asarray(joint_weights, float)
        if self.W.shape != (model.nq,) or np.any(self.W <= 0):
            raise ValueError(f"joint_weights must be {model.nq} positive numbers")
        # Per-tick buffers of the fast path.
        self._v = model.velocity_limit
        self._lb = np.empty(model.nq)
        self._ub = np.empty(model.nq)
        # the base twist (v [m/s], ω [rad/s]) in the model's world frame (the base frame),
        # from the IMU; zeros: a fixed base. The loop sets it before each step (set_base_twist).
        self.base_twist = np.zeros(6)
        # the command the loop last sent [rad/s, m/s]: the centre of the rate window (a·dt a
        # tick, :func:`qp_gaze.kernels.safety.window`) of the next tick's bounds; None (a
        # controller stepped on its own, or after reset): no window (NaN entries: none on
        # those joints). The loop sets it after each tick (set_last_command).
        self.last_command: np.ndarray | None = None

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hard bounds (lb, ub) on q̇: velocity limits ∩ position limits after one tick ∩ the
        braking bounds (:func:`qp_gaze.kernels.safety.velocity_bounds`).

        If q is already outside a limit (pushed there by a disturbance), the bound pulls back
        at no more than the velocity limit; lb ≤ ub always holds.
        """
        lb, ub = self._bounds(q)
        return lb.copy(), ub.copy()

    def _bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`velocity_bounds` into the controller's buffers (overwritten every tick), in
        the rate window around :attr:`last_command` if there is one."""
        m = self.model
        velocity_bounds(np.asarray(q, float), m.lower, m.upper, self._v, m.deceleration_limit,
                        m.servo_lag, m.stop_margin, self.dt, self._lb, self._ub)
        if self.last_command is not None:
            rate_window(self.last_command, m.deceleration_limit, self.dt, self._lb, self._ub)
        return self._lb, self._ub

    def set_last_command(self, qdot: np.ndarray | None) -> None:
        """The command the loop sent this tick (None: forget it): the next tick's bounds keep
        within a·dt of it, as the loop's safety layer does."""
        if qdot is None:
            self.last_command = None
            return
        if self.last_command is None:
            self.last_command = np.zeros(self.model.nq)
        self.last_command[:] = qdot

    def set_base_twist(self, twist: np.ndarray) -> None:
        """The base twist (v [m/s], ω [rad/s], in the model's world frame) of the next ticks:
        the VOR task's feed-forward reads it. Non-finite entries are taken as 0."""
        tw = np.asarray(twist, float).reshape(6)
        self.base_twist[:] = np.where(np.isfinite(tw), tw, 0.0)

    def step(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float) -> ControlResult:
        """One control tick. Updates the model's kinematics at q."""
        start = time.perf_counter()
        bad = [name for name, v in (("q", q), ("r", r), ("rdot", rdot))
               if not np.all(np.isfinite(v))]
        if bad:  # never let NaN/inf reach the kinematics or a solver: hold still
            return ControlResult(np.zeros(self.model.nq), f"fallback: non-finite {', '.join(bad)}"
                                 "; holding", 0, time.perf_counter() - start)
        self.model.update(q)
        result = self._solve(TickState(q=np.asarray(q, float), r=np.asarray(r, float),
                                       rdot=np.asarray(rdot, float), t=float(t),
                                       base_twist=self.base_twist))
        result.solve_time_s = time.perf_counter() - start
        return result

    @abstractmethod
    def _solve(self, state: TickState) -> ControlResult: ...

    def reset(self) -> None:  # noqa: B027 - optional hook, most controllers keep no state
        """Forget warm starts and internal state (the last command is kept: it is the
        robot's, not the controller's)."""


def all_finite(x: np.ndarray) -> bool:
    """np.all(np.isfinite(x)), fast: a finite sum means every entry is finite."""
    return math.isfinite(float(np.add.reduce(x))) or bool(np.all(np.isfinite(x)))


def clip_into_new(x: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """np.clip(x, lb, ub) as a new array (min(max(x, lb), ub), bit for bit)."""
    out = np.maximum(x, lb)
    return np.minimum(out, ub, out=out)
