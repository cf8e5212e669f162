"""The same tasks on placo's ``KinematicsSolver`` — an independent implementation to check ours.

placo loads the *augmented* URDF (virtual prismatic links included) and solves for a step Δq
with position tasks on the two tips, joint-position and velocity limits on (hard), and joints
tasks for the secondary terms. placo's tasks ask for Δq, not q̇, so each velocity request
A·q̇ = b becomes a target one tick ahead: tip target = x_vm + dt·b, joint target = q + dt·b.
Weights are the YAML's, as soft tasks, and placo's regularisation is set to
``controller.qp.damping`` so that both solve the same QP (placo's own strict levels are not
used: a hard gaze task becomes infeasible as soon as a limit blocks it). q̇ = Δq / dt.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import placo

from qp_gaze.controllers.base import Controller, ControlResult, all_finite, clip_into_new
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskSet, TickState


class PlacoController(Controller):
    name = "placo"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None, *, locked: dict[str, float],
                 damping: float) -> None:
        super().__init__(model, tasks, dt, joint_weights)
        self._dir = tempfile.TemporaryDirectory(prefix="qp_gaze_placo_")
        path = Path(self._dir.name) / "augmented.urdf"
        path.write_text(model.urdf_text, encoding="utf-8")
        self.robot = placo.RobotWrapper(str(path), placo.Flags.ignore_collisions)
        self.locked = dict(locked)
        for name, value in self.locked.items():
            self.robot.set_joint(name, value)
        for i, name in enumerate(model.names):
            self.robot.set_joint_limits(name, float(model.lower[i]), float(model.upper[i]))
            self.robot.set_velocity_limit(name, float(model.velocity_limit[i]))
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        for name in self.locked:
            self.solver.mask_dof(name)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = self.dt
        # placo's regularisation ε‖Δq‖² is λ‖q̇‖² in our units (both sides scale by dt²).
        self.solver.problem.regularization = damping
        w = tasks.gaze.weight
        self._tips = []
        for eye in model.eyes:
            task = self.solver.add_position_task(eye.tip_frame, np.zeros(3))
            task.configure(f"gaze_{eye.name}", "soft", w)
            self._tips.append(task)
        # One joints task per secondary task, re-targeted every tick (secondary tasks are
        # selection rows: each row asks one joint for a velocity).
        self._joint_tasks: dict[str, placo.JointsTask] = {}
        # Where each of our joints sits in placo's configuration vector (set/read it whole).
        self._offsets = np.array([self.robot.get_joint_offset(n) for n in model.names])

    def _joints_task(self, key: str, weight: float):
        task = self._joint_tasks.get(key)
        if task is None:
            task = self.solver.add_joints_task()
            self._joint_tasks[key] = task
        task.configure(key, "soft", max(weight, 1e-12))
        return task

    def _solve(self, state: TickState) -> ControlResult:
        m, dt = self.model, self.dt
        robot = self.robot
        q_full = robot.state.q
        q_full[self._offsets] = state.q
        robot.state.q = q_full
        robot.update_kinematics()
        x, _ = m.tips_and_jacobian()
        b = self.tasks.gaze.velocity_into(x, state.r, state.rdot, self._b)
        target = x + dt * b
        for k, task in enumerate(self._tips):
            task.target_world = target[3 * k:3 * k + 3]
        names = m.names
        for t in self.tasks.secondary:
            sel = t.select(m, state)
            task = self._joints_task(t.name, sel[2] if sel is not None else 0.0)
            targets = {}
            if sel is not None:
                idx, bs, _ = sel
                for i, v in zip(idx.tolist(), (state.q[idx] + dt * bs).tolist(), strict=True):
                    targets[names[i]] = v
            task.set_joints(targets)
        try:
            self.solver.solve(True)
        except RuntimeError as exc:
            return ControlResult(np.zeros(m.nq), f"fallback: placo: {exc}")
        qdot = (robot.state.q[self._offsets] - state.q) / dt
        if not all_finite(qdot):
            return ControlResult(np.zeros(m.nq), "fallback: placo returned non-finite q")
        lb, ub = self._bounds(state.q)
        return ControlResult(clip_into_new(qdot, lb, ub), "solved")
