"""qp_gaze — gaze control of redundant robot heads: the virtual mechanism as a QP."""

# first: stamps numba's caches before any kernel is decorated (stale cross-file caches)
from qp_gaze import jit_cache  # noqa: F401
from qp_gaze.camera import PinholeCamera
from qp_gaze.config import Config, load_config
from qp_gaze.controllers import (
    Controller,
    ControlResult,
    PinvController,
    QpController,
    make_controller,
)
from qp_gaze.errors import (
    ConfigError,
    DependencyError,
    ModelError,
    NoSolutionFound,
    QpGazeError,
    RenderError,
)
from qp_gaze.loop import Loop, RunLog
from qp_gaze.model import HeadModel
from qp_gaze.system import System, build
from qp_gaze.tasks import TaskSet

__all__ = [
    "Config",
    "ConfigError",
    "ControlResult",
    "Controller",
    "DependencyError",
    "HeadModel",
    "Loop",
    "ModelError",
    "NoSolutionFound",
    "PinholeCamera",
    "PinvController",
    "QpController",
    "QpGazeError",
    "RenderError",
    "RunLog",
    "System",
    "TaskSet",
    "build",
    "load_config",
    "make_controller",
]
