"""Tasks, one concept a module: gaze (primary), nodding, joint-limit retreat, posture, teleop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qp_gaze.config import TasksConfig
from qp_gaze.errors import ConfigError
from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import SelectionTask, Task, TaskRows, TickState, selection
from qp_gaze.tasks.gaze import GazeTask
from qp_gaze.tasks.joint_limits import JointLimitTask
from qp_gaze.tasks.nodding import NoddingTask
from qp_gaze.tasks.posture import PostureTask
from qp_gaze.tasks.teleop import TeleopTask


@dataclass
class TaskSet:
    """The primary gaze task and the secondary ones, in the order they are summed."""

    gaze: GazeTask
    nodding: NoddingTask
    joint_limits: JointLimitTask
    posture: PostureTask
    teleop: TeleopTask

    @classmethod
    def from_config(cls, cfg: TasksConfig) -> TaskSet:
        return cls(
            gaze=GazeTask(**cfg.gaze.model_dump()),
            nodding=NoddingTask(**cfg.nodding.model_dump()),
            joint_limits=JointLimitTask(**cfg.joint_limits.model_dump()),
            posture=PostureTask(**cfg.posture.model_dump()),
            teleop=TeleopTask(**cfg.teleop.model_dump()),
        )

    @property
    def secondary(self) -> list[Task]:
        return [self.nodding, self.joint_limits, self.teleop, self.posture]

    def secondary_rows(self, model: HeadModel, state: TickState) -> list[TaskRows]:
        return [r for t in self.secondary if (r := t.rows(model, state)) is not None]

    def secondary_select(self, model: HeadModel, state: TickState
                         ) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """:meth:`secondary_rows` as (indices, b, weight) — every secondary task is a selection
        task — in the same order, without building the selection matrices."""
        return [r for t in self.secondary if (r := t.select(model, state)) is not None]

    def check_joints(self, model: HeadModel, source: str) -> None:
        """Raise ConfigError if a task names a joint the model does not control."""
        if self.nodding.joint not in model.joint_names:
            raise ConfigError(source, "tasks.nodding.joint", f"{self.nodding.joint!r} is not a "
                              f"controlled joint ({model.joint_names})")
        for i, j in enumerate(self.teleop.joints):
            if j not in model.joint_names:
                raise ConfigError(source, f"tasks.teleop.joints.{i}", f"{j!r} is not a "
                                  f"controlled joint ({model.joint_names})")


__all__ = [
    "GazeTask",
    "JointLimitTask",
    "NoddingTask",
    "PostureTask",
    "SelectionTask",
    "Task",
    "TaskRows",
    "TaskSet",
    "TeleopTask",
    "TickState",
    "selection",
]
