"""The one controller interface: (q, r, ṙ, t) → q̇ and a status.

Every controller sees the same :class:`HeadModel` and :class:`TaskSet`, and honours the same hard
bounds on q̇ (:meth:`Controller.velocity_bounds`): the velocity limits, and the position limits one
tick ahead, q + q̇·dt ∈ [q_lo, q_hi] (virtual lengths included).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskSet, TickState


@dataclass
class ControlResult:
    """Joint velocities [rad/s, m/s for virtual lengths] and how they were found."""

    qdot: np.ndarray
    status: str  # "solved", or why a fallback was used
    iterations: int = 0
    solve_time_s: float = 0.0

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

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hard bounds (lb, ub) on q̇: velocity limits ∩ position limits after one tick.

        If q is already outside a limit (pushed there by a disturbance), the bound pulls back
        at no more than the velocity limit; lb ≤ ub always holds.
        """
        v = self.model.velocity_limit
        lb = np.clip((self.model.lower - q) / self.dt, -v, v)
        ub = np.clip((self.model.upper - q) / self.dt, -v, v)
        return lb, ub

    def step(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float) -> ControlResult:
        """One control tick. Updates the model's kinematics at q."""
        start = time.perf_counter()
        self.model.update(q)
        result = self._solve(TickState(q=np.asarray(q, float), r=np.asarray(r, float),
                                       rdot=np.asarray(rdot, float), t=float(t)))
        result.solve_time_s = time.perf_counter() - start
        return result

    @abstractmethod
    def _solve(self, state: TickState) -> ControlResult: ...

    def reset(self) -> None:  # noqa: B027 - optional hook, most controllers keep no state
        """Forget warm starts and internal state."""
