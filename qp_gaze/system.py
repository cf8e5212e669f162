"""Wire a validated config into the parts: model, tasks, controller, sim, scenario.

This is the Python API's front door::

    cfg = qp_gaze.load_config("tasks/default.yaml", ["tasks.gaze.kp=12"])
    system = qp_gaze.build(cfg)          # HeadModel, TaskSet, Controller, Scenario, sim
    result = system.controller.step(q, r, rdot, t)
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from qp_gaze.behaviour import check_commands
from qp_gaze.config import Config, robot_key
from qp_gaze.controllers import Controller, make_controller
from qp_gaze.errors import (
    ConfigError,
    DependencyError,
    ModelError,
    QpGazeError,
    RenderError,
    one_line,
)
from qp_gaze.model import HeadModel
from qp_gaze.perception import Perception
from qp_gaze.scenarios import Scenario
from qp_gaze.sim import gl
from qp_gaze.sim.kinematic import KinematicSim
from qp_gaze.tasks import TaskSet

log = logging.getLogger("qp_gaze")

if TYPE_CHECKING:
    from qp_gaze.sim.mujoco import MujocoSim


@dataclass
class System:
    cfg: Config
    model: HeadModel
    tasks: TaskSet
    controller: Controller
    scenario: Scenario
    sim: KinematicSim | MujocoSim | Any  # or a robot's face (qp_gaze.ros2.client)
    perception: Perception
    q0: np.ndarray  # initial q (head joints + virtual lengths)


def initial_configuration(cfg: Config, model: HeadModel) -> np.ndarray:
    """The rest pose, overridden by ``sim.initial``; must lie inside the limits."""
    q = model.rest.copy()
    for name, value in cfg.sim.initial.items():
        key = f"sim.initial.{name}"
        if name not in model.names:
            raise cfg.error(key, f"unknown joint; controlled: {model.names}")
        i = model.index(name)
        if not model.lower[i] <= value <= model.upper[i]:
            raise cfg.error(key, f"{value} is outside the limits [{model.lower[i]}, "
                            f"{model.upper[i]}]")
        q[i] = value
    return q


@contextmanager
def loading(file: str, key: str, what: str) -> Iterator[None]:
    """Turn an exception of a dependency (anything but our own errors) into a
    :class:`DependencyError` that names the file, the key and what failed, on one line."""
    try:
        yield
    except QpGazeError:
        raise
    except Exception as exc:
        raise DependencyError(file, key, f"{what}: {one_line(exc)}") from exc


def _reattributed(cfg: Config, exc: ConfigError) -> ConfigError:
    """A part's error about a task-file key, blamed where that key came from (``--set``, a
    ``base:`` file or the task file)."""
    return type(exc)(cfg.file_of(exc.key), exc.key, exc.message)


def build_model(cfg: Config) -> HeadModel:
    """The controller's model; errors name the file and key they come from (the robot file
    for the robot section, the task file or ``--set`` for ``limits``)."""
    calibration = None
    if cfg.calibration is not None:
        from qp_gaze.calibration.apply import Calibration

        calibration = Calibration.load(cfg.calibration)
    try:
        with loading(str(cfg.robot_source), robot_key(cfg, "urdf"),
                     f"pinocchio cannot load {cfg.robot.urdf}"):
            return HeadModel.from_config(cfg.robot, cfg.limits, source=str(cfg.robot_source),
                                         calibration=calibration)
    except DependencyError:
        raise
    except ModelError as exc:
        if exc.key.startswith("limits."):
            raise _reattributed(cfg, exc) from None
        key = robot_key(cfg, exc.key)
        file = "--set" if cfg.file_of(f"robot.{exc.key}") == "--set" else str(cfg.robot_source)
        raise ModelError(file, f"robot.{exc.key}" if file == "--set" else key,
                         exc.message) from None


_reported: set[tuple[str, tuple[tuple[str, float], ...]]] = set()


def report_default_locks(source: str, locks: dict[str, float]) -> None:
    """Say once per process which joints were locked by default, at which values."""
    key = (source, tuple(sorted(locks.items())))
    if not locks or key in _reported:
        return
    _reported.add(key)
    values = ", ".join(f"{n}={v:.6g}" for n, v in locks.items())
    log.info("%s: locked %d joint(s) neither controlled nor given under locked, at their "
             "neutral values clipped into range (mimic joints: following their leader): %s",
             source, len(locks), values)


def _check_sim(cfg: Config, kind: str) -> None:
    """The checks of ``sim.kind`` against the rest of the file (before anything is built);
    for MuJoCo also that it imports (it refuses a ``MUJOCO_GL`` it does not know)."""
    if cfg.base_motion.kind != "fixed" and kind != "mujoco":
        raise cfg.error("base_motion.kind", "a moving base lives in the MuJoCo scene: use "
                        "sim.kind: mujoco (--sim mujoco, not --robot), or kind: fixed")
    if kind == "robot":  # a robot's face: its own world (scene, occluder, model errors)
        if cfg.perception.mode == "projected":
            raise cfg.error("perception.mode", "a robot's face has no simulated cameras to "
                            "project the target through; allowed with --robot: rendered (the "
                            "robot's images), truth (the task file's target)")
        return
    if kind == "mujoco":
        if cfg.robot.mjcf is None:
            raise ConfigError(str(cfg.robot_source), robot_key(cfg, "mjcf"), "--sim mujoco "
                              "needs the robot's MJCF scene; give robot.mjcf or use sim.kind: "
                              "kinematic")
        try:
            import qp_gaze.sim.mujoco  # noqa: F401
        except Exception as exc:  # e.g. MUJOCO_GL names a platform this machine does not have
            raise RenderError(gl.describe_failure(exc, "be imported")) from exc
        return
    me = cfg.model_errors
    if (me.link_offset_mm or me.joint_offset_deg or me.camera_mount_deg or me.focal_pct
            or me.principal_px):
        raise cfg.error("model_errors", "model errors perturb the simulated head and need "
                        "sim.kind: mujoco (or --sim mujoco)")
    if cfg.scenario.occlusion_s:
        raise cfg.error("scenario.occlusion_s", "the occluder lives in the MuJoCo scene: use "
                        "sim.kind: mujoco, or occlusion_s: []")
    if cfg.perception.mode == "rendered":
        raise cfg.error("perception.mode", "rendered perception needs images: use sim.kind: "
                        "mujoco (--sim mujoco), or perception.mode projected or truth with the "
                        "kinematic sim")


def _mujoco_sim(cfg: Config, model: HeadModel, control_hz: float | None = None) -> MujocoSim:
    """The MuJoCo simulation of the robot's MJCF (imported by :func:`_check_sim`); MuJoCo's
    failure to load the scene becomes a one-line error."""
    from qp_gaze.sim.base_motion import BaseMotion
    from qp_gaze.sim.model_errors import ModelErrors
    from qp_gaze.sim.mujoco import MujocoSim

    n = model.n_joints
    with loading(str(cfg.robot_source), robot_key(cfg, "mjcf"),
                 f"MuJoCo cannot use the scene {cfg.robot.mjcf}"):
        sim = MujocoSim(cfg.robot.mjcf, model.joint_names, model.lower[:n], model.upper[:n],
                        cfg.sim.physics_hz, control_hz or cfg.controller.rate_hz,
                        locked=model.locked,
                        errors=ModelErrors(**cfg.model_errors.model_dump()),
                        base_motion=BaseMotion.from_config(cfg.base_motion))
    report_default_locks(str(cfg.robot.mjcf), sim.default_locked)
    return sim


def make_sim(cfg: Config, model: HeadModel, kind: str,
             control_hz: float | None = None) -> KinematicSim | MujocoSim:
    """The simulated head of ``kind`` (kinematic | mujoco), stepped at ``control_hz`` (default
    ``controller.rate_hz``), with the file's model errors (MuJoCo only).

    Raises:
        ConfigError: MuJoCo without an MJCF, or model errors without MuJoCo.
        RenderError: MuJoCo cannot be imported with this process's ``MUJOCO_GL``.
    """
    _check_sim(cfg, kind)
    if kind == "mujoco":
        return _mujoco_sim(cfg, model, control_hz)
    n = model.n_joints
    return KinematicSim(model.joint_names, model.lower[:n], model.upper[:n])


def build(cfg: Config, mode: str | None = None, sim: str | None = None,
          robot: Any = None) -> System:
    """Build every part from ``cfg``; ``mode``/``sim`` override ``controller.mode``/``sim.kind``;
    ``robot``, a factory ``robot(cfg, model)`` of a robot's face (e.g.
    :meth:`qp_gaze.ros2.client.Ros2Robot.from_config`), replaces the simulation: the head is
    then a robot, which has its own world (scene, target, model errors).

    Every check runs before the MuJoCo simulation is made (the last part built); if anything
    after it fails, it is closed again.

    Raises:
        ConfigError: when the file names joints or frames the robot does not have, or a
            dependency (pinocchio, placo, MuJoCo) cannot load a file it names — each named
            with its file (``--set`` for an override) and key.
        RenderError: MuJoCo cannot be imported with this process's ``MUJOCO_GL``.
    """
    kind = "robot" if robot is not None else sim or cfg.sim.kind
    _check_sim(cfg, kind)
    model = build_model(cfg)
    report_default_locks(str(cfg.robot_source), model.default_locked)
    tasks = TaskSet.from_config(cfg.tasks)
    try:
        tasks.check_joints(model, str(cfg.source))
    except ConfigError as exc:
        raise _reattributed(cfg, exc) from None
    for name in cfg.controller.joint_weights:
        if name not in model.names:
            raise cfg.error(f"controller.joint_weights.{name}",
                            f"unknown joint; controlled: {model.names}")
    placo_loads = (mode or cfg.controller.mode) == "placo"  # the URDF, as pinocchio did
    guard = (loading(str(cfg.robot_source), robot_key(cfg, "urdf"),
                     f"placo cannot load {cfg.robot.urdf}") if placo_loads else nullcontext())
    if placo_loads:  # its refusals of task shapes are the task file's, not the URDF's
        from qp_gaze.controllers.placo import check_tasks

        try:
            check_tasks(tasks)
        except ConfigError as exc:
            raise _reattributed(cfg, exc) from None
    try:
        with guard:
            controller = make_controller(cfg.controller, model, tasks, cfg.robot, mode)
    except DependencyError:
        raise
    except ConfigError as exc:
        raise _reattributed(cfg, exc) from None
    try:
        perception = Perception.from_config(cfg.perception, model, seed=cfg.run.seed)
    except ConfigError as exc:
        raise _reattributed(cfg, exc) from None
    try:
        check_commands(cfg.scenario.commands, model, tasks, str(cfg.source))
    except ConfigError as exc:
        raise _reattributed(cfg, exc) from None
    q0 = initial_configuration(cfg, model)
    scenario = Scenario.from_config(cfg.scenario)
    n = model.n_joints
    # last: a MuJoCo sim holds a renderer, a robot's face a connection
    simulation = make_sim(cfg, model, kind) if robot is None else robot(cfg, model)
    try:
        simulation.reset(q0[:n])
        return System(cfg, model, tasks, controller, scenario, simulation, perception, q0)
    except BaseException:
        close = getattr(simulation, "close", None)
        if close is not None:
            close()
        raise
