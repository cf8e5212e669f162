"""Wire a validated config into the parts: model, tasks, controller, sim, scenario.

This is the Python API's front door::

    cfg = qp_gaze.load_config("tasks/default.yaml", ["tasks.gaze.kp=12"])
    system = qp_gaze.build(cfg)          # HeadModel, TaskSet, Controller, Scenario, sim
    result = system.controller.step(q, r, rdot, t)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from qp_gaze.config import Config, robot_key
from qp_gaze.controllers import Controller, make_controller
from qp_gaze.errors import ConfigError, ModelError
from qp_gaze.model import HeadModel
from qp_gaze.perception import Perception
from qp_gaze.scenarios import Scenario
from qp_gaze.sim.kinematic import KinematicSim
from qp_gaze.tasks import TaskSet

if TYPE_CHECKING:
    from qp_gaze.sim.mujoco import MujocoSim


@dataclass
class System:
    cfg: Config
    model: HeadModel
    tasks: TaskSet
    controller: Controller
    scenario: Scenario
    sim: KinematicSim | MujocoSim
    perception: Perception
    q0: np.ndarray  # initial q (head joints + virtual lengths)


def initial_configuration(cfg: Config, model: HeadModel) -> np.ndarray:
    """The rest pose, overridden by ``sim.initial``; must lie inside the limits."""
    q = model.rest.copy()
    src = str(cfg.source)
    for name, value in cfg.sim.initial.items():
        if name not in model.names:
            raise ConfigError(src, f"sim.initial.{name}", f"unknown joint; controlled: "
                              f"{model.names}")
        i = model.index(name)
        if not model.lower[i] <= value <= model.upper[i]:
            raise ConfigError(src, f"sim.initial.{name}", f"{value} is outside the limits "
                              f"[{model.lower[i]}, {model.upper[i]}]")
        q[i] = value
    return q


def build_model(cfg: Config) -> HeadModel:
    """The controller's model; errors name the file and key they come from (the robot file
    for the robot section, the task file for ``limits``)."""
    try:
        return HeadModel.from_config(cfg.robot, cfg.limits, source=str(cfg.robot_source))
    except ModelError as exc:
        if exc.key.startswith("limits."):
            raise ModelError(str(cfg.source), exc.key, exc.message) from None
        raise ModelError(str(cfg.robot_source), robot_key(cfg, exc.key), exc.message) from None


def build(cfg: Config, mode: str | None = None, sim: str | None = None) -> System:
    """Build every part from ``cfg``; ``mode``/``sim`` override ``controller.mode``/``sim.kind``.

    Raises:
        ConfigError: when the file names joints or frames the robot does not have.
    """
    model = build_model(cfg)
    tasks = TaskSet.from_config(cfg.tasks)
    tasks.check_joints(model, str(cfg.source))
    for name in cfg.controller.joint_weights:
        if name not in model.names:
            raise ConfigError(str(cfg.source), f"controller.joint_weights.{name}",
                              f"unknown joint; controlled: {model.names}")
    try:
        controller = make_controller(cfg.controller, model, tasks, cfg.robot, mode)
    except ConfigError as exc:
        raise ConfigError(str(cfg.source), exc.key, exc.message) from None
    n = model.n_joints
    kind = sim or cfg.sim.kind
    if kind == "mujoco":
        if cfg.robot.mjcf is None:
            raise ConfigError(str(cfg.source), "robot.mjcf", "--sim mujoco needs the robot's "
                              "MJCF scene; give robot.mjcf or use sim.kind: kinematic")
        from qp_gaze.sim.model_errors import ModelErrors
        from qp_gaze.sim.mujoco import MujocoSim

        simulation = MujocoSim(cfg.robot.mjcf, model.joint_names, model.lower[:n],
                               model.upper[:n], cfg.sim.physics_hz, cfg.controller.rate_hz,
                               locked=dict(cfg.robot.locked),
                               errors=ModelErrors(**cfg.model_errors.model_dump()))
    else:
        me = cfg.model_errors
        if me.link_offset_mm or me.joint_offset_deg or me.camera_mount_deg:
            raise ConfigError(str(cfg.source), "model_errors", "model errors perturb the "
                              "simulated head and need sim.kind: mujoco (or --sim mujoco)")
        simulation = KinematicSim(model.joint_names, model.lower[:n], model.upper[:n])
    if cfg.scenario.occlusion_s and kind != "mujoco":
        raise ConfigError(str(cfg.source), "scenario.occlusion_s", "the occluder lives in the "
                          "MuJoCo scene: use sim.kind: mujoco, or occlusion_s: []")
    if cfg.perception.mode == "rendered" and kind != "mujoco":
        raise ConfigError(str(cfg.source), "perception.mode", "rendered perception needs "
                          "images: use sim.kind: mujoco (--sim mujoco), or perception.mode "
                          "projected or truth with the kinematic sim")
    try:
        perception = Perception.from_config(cfg.perception, model, seed=cfg.run.seed)
    except ConfigError as exc:
        raise ConfigError(str(cfg.source), exc.key, exc.message) from None
    q0 = initial_configuration(cfg, model)
    simulation.reset(q0[:n])
    return System(cfg, model, tasks, controller, Scenario.from_config(cfg.scenario),
                  simulation, perception, q0)
