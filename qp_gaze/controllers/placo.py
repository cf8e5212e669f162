"""The same tasks on placo's ``KinematicsSolver`` — an independent implementation to check ours.

placo loads the *augmented* URDF (virtual prismatic links included, kinematics only: no meshes
to find, :mod:`qp_gaze.urdf`) and solves for a step Δq with joint-position and velocity limits
on (hard). placo's tasks ask for Δq, not q̇, so each velocity request A·q̇ = b becomes a target
one tick ahead, by row shape:

- frame-point rows (the gaze task's tips, any PointTask) → a position task per frame, target
  x + dt·b (the gaze rows' b includes every feed-forward task's term);
- joint-selection rows (JointTask) → one joints task per task, target q + dt·b;
- bounds (BoundsTask) → the joint's velocity limit for the tick, where the bounds are
  symmetric (|q̇ᵢ| ≤ v, e.g. blocking: v = 0); other bounds give a fallback saying so;
- general rows (RowsTask) have no placo counterpart: refused when the controller is built.

The hard bounds are placo's own constraints: every tick its joint limits are set to
q + dt·[lb, ub], the velocity, position and braking bounds of :meth:`Controller.velocity_bounds`
(placo's joint-limit constraint keeps q + Δq inside them), with its velocity limits on as well.
Its answer is returned before and after the projection onto the bounds (``raw_qdot``, ``qdot``).

Weights are the YAML's, as soft tasks, and placo's regularisation is set to
``controller.qp.damping`` so that both solve the same QP (placo's own strict levels are not
used: a hard gaze task becomes infeasible as soon as a limit blocks it). q̇ = Δq / dt.

A target beyond the virtual links' reach is pulled back along each eye's line of sight
(:mod:`qp_gaze.tasks.gaze`), whose rows are A = J_x − (I − M)·J_c, not the tip Jacobian J_x a
placo position task uses; the difference, the target motion the head itself causes, is fed
forward from the previous tick's q̇ — exact at rest and one tick late in motion (without it, the
posture task drifting the neck through J_x's null space kept the image 0.03 px off at 30 m).
"""

from __future__ import annotations

import numpy as np
import placo

from qp_gaze.controllers.base import Controller, ControlResult, all_finite, clip_into_new
from qp_gaze.errors import ConfigError
from qp_gaze.model import HeadModel
from qp_gaze.tasks import JOINT, POINT, ROWS, TaskSet, TickState


def check_tasks(tasks: TaskSet) -> None:
    """Refuse the task shapes placo has no counterpart for (before anything is loaded, so that
    the refusal is not mistaken for placo failing on the URDF).

    Raises:
        ConfigError: a task gives general rows (RowsTask); key ``controller.mode``.
    """
    rows_tasks = [t.name for t in tasks if t.shape == ROWS]
    if rows_tasks:
        raise ConfigError("", "controller.mode", "placo mode maps frame-point, "
                          f"joint-selection and bounds tasks; tasks {rows_tasks} give general "
                          "rows (use qp or pinv)")


class PlacoController(Controller):
    name = "placo"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None, *, locked: dict[str, float],
                 damping: float) -> None:
        check_tasks(tasks)
        super().__init__(model, tasks, dt, joint_weights)
        # The augmented URDF as text, kinematics only (no meshes to find: qp_gaze.urdf).
        self.robot = placo.RobotWrapper("", placo.Flags.ignore_collisions, model.urdf_text)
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
        # One placo task per frame of a point task and per joint task, re-targeted every tick.
        self._frame_tasks: dict[tuple[str, str], object] = {}
        self._joint_tasks: dict[str, placo.JointsTask] = {}
        self._tips = [self._frame_task(tasks.primary.name, f, tasks.primary.weight)
                      for f in tasks.primary.frames(model)]
        # Where each of our joints sits in placo's configuration vector (set/read it whole).
        self._offsets = np.array([self.robot.get_joint_offset(n) for n in model.names])
        self._limited: set[int] = set()
        self.reset()

    def _frame_task(self, task: str, frame: str, weight: float):
        key = (task, frame)
        t = self._frame_tasks.get(key)
        if t is None:
            t = self.solver.add_position_task(frame, np.zeros(3))
            self._frame_tasks[key] = t
        t.configure(f"{task}_{frame}", "soft", max(weight, 1e-12))
        return t

    def _joints_task(self, key: str, weight: float):
        task = self._joint_tasks.get(key)
        if task is None:
            task = self.solver.add_joints_task()
            self._joint_tasks[key] = task
        task.configure(key, "soft", max(weight, 1e-12))
        return task

    def _point_targets(self, name: str, frames: list[str], b: np.ndarray | None,
                       weight: float) -> None:
        dt, m = self.dt, self.model
        for k, f in enumerate(frames):
            task = self._frame_task(name, f, weight if b is not None else 0.0)
            x = m.frame_pose(f)[1]
            task.target_world = x if b is None else x + dt * b[3 * k:3 * k + 3]

    def _velocity_limits(self, state: TickState) -> str:
        """The bounds tasks as this tick's velocity limits; '' or why they cannot be."""
        m = self.model
        lb, ub = np.full(m.nq, -np.inf), np.full(m.nq, np.inf)
        self.tasks.limit(m, state, lb, ub)
        limited = set(np.flatnonzero(np.isfinite(lb) | np.isfinite(ub)).tolist())
        for i in self._limited - limited:
            self.robot.set_velocity_limit(m.names[i], float(m.velocity_limit[i]))
        self._limited = limited
        for i in limited:
            if lb[i] != -ub[i] or ub[i] < 0:
                return (f"placo: bounds [{lb[i]:.3g}, {ub[i]:.3g}] rad/s on {m.names[i]} are "
                        "not symmetric about 0 (placo has velocity limits only)")
            self.robot.set_velocity_limit(m.names[i], float(min(ub[i], m.velocity_limit[i])))
        return ""

    def _solve(self, state: TickState) -> ControlResult:
        m, dt = self.model, self.dt
        robot = self.robot
        q_full = robot.state.q
        q_full[self._offsets] = state.q
        robot.state.q = q_full
        robot.update_kinematics()
        gaze = self.tasks.primary_rows(m, state)
        x = np.concatenate([m.frame_pose(f)[1] for f in gaze.frames])
        # placo's position task asks J_x·Δq; a pulled-back target's rows are A = J_x − D,
        # D = (I − M)·J_c: the target motion the head causes, D·q̇, goes forward from the
        # last tick's q̇ (0 within reach, where A = J_x)
        Jx = np.vstack([m.frame_jacobian(f) for f in gaze.frames])
        target = x + dt * (gaze.b + (Jx - gaze.A) @ self._qdot_prev)
        for k, task in enumerate(self._tips):
            task.configure(f"{self.tasks.primary.name}_{gaze.frames[k]}", "soft", gaze.weight)
            task.target_world = target[3 * k:3 * k + 3]
        names = m.names
        for t in self.tasks.secondary:
            rows = t.rows(m, state)
            if t.shape == POINT:
                self._point_targets(t.name, t.frames(m), None if rows is None else rows.b,
                                    0.0 if rows is None else rows.weight)
                continue
            assert t.shape == JOINT
            task = self._joints_task(t.name, rows.weight if rows is not None else 0.0)
            targets = {}
            if rows is not None:
                idx = rows.joints
                for i, v in zip(idx.tolist(), (state.q[idx] + dt * rows.b).tolist(),
                                strict=True):
                    targets[names[i]] = v
            task.set_joints(targets)
        if self.tasks.bounds:
            why = self._velocity_limits(state)
            if why:
                return ControlResult(np.zeros(m.nq), f"fallback: {why}; holding")
        lb, ub = self._bounds(state.q)
        # this tick's bounds as placo's joint limits (they hold the braking bound, which
        # placo's own velocity and position limits do not know)
        lo, hi = state.q + dt * lb, state.q + dt * ub
        for i, name in enumerate(names):
            robot.set_joint_limits(name, float(lo[i]), float(hi[i]))
        try:
            self.solver.solve(True)
        except RuntimeError as exc:
            return ControlResult(np.zeros(m.nq), f"fallback: placo: {exc}")
        qdot = (robot.state.q[self._offsets] - state.q) / dt
        if not all_finite(qdot):
            return ControlResult(np.zeros(m.nq), "fallback: placo returned non-finite q")
        sent = clip_into_new(qdot, lb, ub)
        self._qdot_prev = sent
        return ControlResult(sent, "solved", raw_qdot=qdot)

    def reset(self) -> None:
        """Forget the previous tick's q̇ (the far-target feed-forward's)."""
        self._qdot_prev = np.zeros(self.model.nq)
