"""Fit a built :class:`~qp_gaze.system.System` to the robot it drives over ROS 2: connect,
compile first, run the task file's scenario on the robot's clock, let ``/gaze/target`` point
the head (``qp-gaze run --robot ros2``, :func:`qp_gaze.experiment.run_experiment`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from qp_gaze.perception.pipeline import Estimate, Perception
from qp_gaze.ros2.client import Ros2Robot


class GazeTargetPerception:
    """Perception with ``/gaze/target`` on top: while the robot face has a fresh point, it is
    the target (ṙ = 0, status ``truth``: given, not perceived); otherwise perception's own
    estimate. Everything else is the wrapped :class:`Perception`'s."""

    def __init__(self, inner: Perception, robot: Ros2Robot) -> None:
        self.inner = inner
        self.robot = robot

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def estimate(self, t: float) -> Estimate:
        point = self.robot.gaze_target()
        est = self.inner.estimate(t)
        if point is None:
            return est
        return Estimate(t, point, np.zeros(3), "truth", est.uv, est.triangulation_residual_m,
                        est.cameras)


class RobotClockScenario:
    """The task file's scenario on the robot's clock: the loop's t is the robot's t − t0, so
    that the controller's log shows the target the robot (serving the same file) shows."""

    def __init__(self, inner: Any, robot: Ros2Robot) -> None:
        self.inner, self.robot = inner, robot

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _t(self, t: float) -> float:
        return t + (self.robot.t0 or 0.0)

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.target(self._t(t))

    def occluded(self, t: float) -> bool:
        return self.inner.occluded(self._t(t))

    def segment_start(self, t: float) -> float:
        """In the loop's time; a segment that began before the controller did starts with
        it (settling counts from the controller's start)."""
        return max(self.inner.segment_start(self._t(t)) - (self.robot.t0 or 0.0), 0.0)

    def segment(self, t: float) -> int:
        return self.inner.segment(self._t(t))


def warm_up(system: Any) -> None:
    """Compile what the first tick would compile (numba: the controller's kernels, the safety
    layer; seconds) before the robot's clock matters; the controller is reset after. A target
    100 m out too: the first target beyond the virtual links' reach would otherwise load the
    pulled-back task's kernels then (5–15 ms in one tick, ≈ 0.3 s with a stale cache)."""
    from qp_gaze.kernels.safety import count_beyond, count_outside, safety_layer
    from qp_gaze.loop import ASKED_TOL, VIOLATION_TOL, _all_finite

    m, q = system.model, system.q0.copy()
    near = system.perception.rest_point
    m.update(q)
    eyes = m.eye_points()[0].mean(axis=0)  # the narrow cameras' centres
    far = near + 100.0 * (near - eyes) / np.linalg.norm(near - eyes)
    for target in (near, far):
        system.controller.step(q, target, np.zeros(3), 0.0)
    system.controller.reset()
    dt = 1.0 / system.cfg.controller.rate_hz
    safety_layer(q, np.zeros(m.nq), m.lower, m.upper, m.velocity_limit, m.deceleration_limit,
                 m.servo_lag, m.stop_margin, dt, m.n_joints, np.zeros(m.nq),
                 *np.empty((3, m.nq)))
    count_beyond(q, np.zeros(m.nq), m.lower, m.upper, dt, VIOLATION_TOL)
    zero = np.zeros(m.nq)
    if _all_finite(zero, zero):  # the loop's "asked" count, as in Loop.tick
        count_outside(q, zero, m.lower, m.upper, m.velocity_limit, m.deceleration_limit,
                      m.servo_lag, m.stop_margin, dt, ASKED_TOL, *np.empty((2, m.nq)))


def connect(system: Any) -> Ros2Robot:
    """Connect the system's robot face and fit the system to it: the loop starts from the
    measured q, the scenario runs on the robot's clock, ``/gaze/target`` can point the head.

    Raises:
        RobotLost, SecondController: see :meth:`Ros2Robot.connect`.
    """
    robot: Ros2Robot = system.sim
    warm_up(system)
    q = robot.connect()
    system.q0[: robot.n] = q
    system.scenario = RobotClockScenario(system.scenario, robot)
    system.perception = GazeTargetPerception(system.perception, robot)
    return robot
