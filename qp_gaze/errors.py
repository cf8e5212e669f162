"""Typed exceptions of qp_gaze.

Every error a user can cause names *where* (file and key path) and *what is allowed*, so a
command-line front end can print it as one line and exit with code 2.
"""

from __future__ import annotations


class QpGazeError(Exception):
    """Base class of every error qp_gaze raises on purpose."""


class ConfigError(QpGazeError):
    """A task or robot file (or a ``--set`` override) is malformed.

    Attributes:
        file: The file the problem was found in (``"--set"`` for command-line overrides).
        key: Dotted key path inside that file, e.g. ``tasks.gaze.kp``; empty for the whole file.
        message: What is wrong and what is allowed.
    """

    def __init__(self, file: str, key: str, message: str) -> None:
        self.file = str(file)
        self.key = key
        self.message = message
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(f"{where}: {message}")


class ModelError(ConfigError):
    """The ``robot:`` section does not fit the URDF it names (frame, joint, eye count…)."""


class NoSolutionFound(QpGazeError):
    """A QP backend did not return a usable solution this tick."""

    def __init__(self, solver: str, status: str) -> None:
        self.solver = solver
        self.status = status
        super().__init__(f"{solver} found no solution: {status}")
