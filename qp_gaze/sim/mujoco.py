"""MuJoCo simulation of a head: the same face as :class:`~qp_gaze.sim.kinematic.KinematicSim`.

Each head joint of the MJCF has a position servo ``<joint>_pos`` (kp) and a ``velocity``
actuator ``<joint>_vel`` (kv): a PD servo with velocity feed-forward. The position servo is an
integrator actuator (robots/generate.py): its activation is the set-point, which MuJoCo itself
ramps at ctrl = q̇ **at every physics step** and clamps to the joint range (``actrange``, here
narrowed to the configured limits); with ``actearly`` each step's force uses the set-point at the
step's end. The velocity actuator gets the set-point's rate as feed-forward (0 once it sits on a
limit). So :meth:`MujocoSim.step` sets two ctrl vectors and makes one ``mj_step(nstep=k)`` call
per control tick — only in a tick where a set-point runs into a limit does it split the tick
where the feed-forward changes. A set-point that jumped once per control tick instead would make
a stiff servo ring.

The MJCF bodies carry ``gravcomp="1"`` (see robots/generate.py): gravity is cancelled by a
passive force, so the servo does not sag and the effort limits are all for motion. As nothing
else in the scene feels gravity, the sim then disables gravity and its compensation together
(:func:`gravity_is_compensated`): the same dynamics, one pass less per physics step.

Joints the controller does not control are held at their ``locked`` value — by their position
servos where the MJCF has them, else pinned by a joint equality — or, when not given, at their
reference position clipped into range (:attr:`MujocoSim.default_locked`); joints an MJCF couples
to others (a joint equality: the MJCF's mimic) follow them. Camera poses come from MuJoCo's
own ``cam_xpos``/``cam_xmat`` (ground truth, independent of pinocchio), in the OpenCV optical
convention (+z forward, +x right, +y down).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from qp_gaze.camera import PinholeCamera
from qp_gaze.errors import RenderError
from qp_gaze.sim import base_motion as bm
from qp_gaze.sim import gl
from qp_gaze.sim.model_errors import ModelErrors, apply_model_errors, camera_intrinsics
from qp_gaze.sim.render import make_renderer, render_camera, update_derived

FLIP = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera frame (-z forward, +y up) <-> optical frame
_FLIP_COLUMNS = np.diag(FLIP)  # R · FLIP negates R's last two columns


@njit(cache=True)
def _plan_tick(qdot: np.ndarray, act: np.ndarray, offset: np.ndarray, sp_lo: np.ndarray,
               sp_hi: np.ndarray, vel_lo: np.ndarray, vel_hi: np.ndarray, kh: float,
               sp0: np.ndarray, ff: np.ndarray) -> tuple[int, bool]:
    """One tick of :meth:`MujocoSim.step` before stepping, in one call: non-finite entries of
    qdot → 0 (counted); sp0 ← the set-points (act − offset); ff ← the velocity feed-forward
    qdot clipped to its control range — 0 for a set-point sitting on its limit and pushed
    against it (it stays there all tick). Returns (non-finite entries, whether some set-point
    reaches a limit during the tick: the split of ``_step_into_limits``)."""
    bad = 0
    split = False
    for i in range(qdot.shape[0]):
        if not math.isfinite(qdot[i]):
            qdot[i] = 0.0
            bad += 1
    for i in range(qdot.shape[0]):
        v = qdot[i]
        s0 = act[i] - offset[i]
        sp0[i] = s0
        ff[i] = min(max(v, vel_lo[i]), vel_hi[i])
        end = s0 + kh * v
        if end >= sp_lo[i] and end <= sp_hi[i]:
            continue  # free all tick
        if (s0 >= sp_hi[i] and v >= 0) or (s0 <= sp_lo[i] and v <= 0):
            ff[i] = 0.0  # stuck on its limit
        else:
            split = True
    return bad, split


@njit(cache=True)
def _camera_rows(cam_xmat: np.ndarray, cam_xpos: np.ndarray, target: np.ndarray,
                 ids: np.ndarray, out: np.ndarray, vec: np.ndarray) -> None:
    """out[i] ← [R (row-major), p] of camera ids[i] in the optical convention (xmat · FLIP:
    the last two columns negated), vec[i] ← target − p (the ray to cast)."""
    for i in range(ids.shape[0]):
        c = ids[i]
        for r in range(3):
            out[i, 3 * r] = cam_xmat[c, 3 * r]
            out[i, 3 * r + 1] = -cam_xmat[c, 3 * r + 1]
            out[i, 3 * r + 2] = -cam_xmat[c, 3 * r + 2]
        for j in range(3):
            out[i, 9 + j] = cam_xpos[c, j]
            vec[i, j] = target[j] - cam_xpos[c, j]
STEP_TOL_S = 1e-9  # dt must be a whole number of physics steps within this


def _span(idx: np.ndarray) -> slice | np.ndarray:
    """The index array as a slice when it is a contiguous ascending run (numpy then indexes a
    view instead of gathering — the per-tick reads and writes of ctrl, act and qpos), else
    unchanged."""
    idx = np.asarray(idx, dtype=int)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def gravity_is_compensated(m: mujoco.MjModel) -> bool:
    """Whether gravity has no effect on the dynamics: every body with mass that can move (not
    welded to the world, not a mocap body) is fully gravity-compensated (``gravcomp="1"``, a
    passive force, not routed through the actuators). Then MuJoCo's gravity term and the
    compensation cancel exactly, and disabling both computes the same motion."""
    moving = (m.body_weldid != 0) & (m.body_mocapid < 0) & (m.body_mass > 0)
    return bool(np.all(m.body_gravcomp[moving] == 1.0)) and not m.jnt_actgravcomp.any()


BASE_ARMATURE = 1.0e6  # [kg or kg·m²] of the base joints: the head's reaction cannot move them


def _with_moving_base(mjcf_path: str | Path) -> mujoco.MjModel:
    """The scene with six driven joints under ``base_link`` and an IMU on it."""
    spec = mujoco.MjSpec.from_file(str(mjcf_path))
    base = spec.body("base_link")
    if base is None:
        raise ValueError(f"{mjcf_path} has no body 'base_link' to move")
    if base.parent.name != "world":
        raise ValueError(f"{mjcf_path}: 'base_link' must be a child of the world to be moved")
    axes = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}
    for name, axis in zip(bm.JOINTS, ("x", "y", "z", "z", "y", "x"), strict=True):
        kind = mujoco.mjtJoint.mjJNT_SLIDE if name in bm.JOINTS[:3] else mujoco.mjtJoint.mjJNT_HINGE
        base.add_joint(name=name, type=kind, axis=axes[axis], armature=BASE_ARMATURE)
    base.add_site(name="imu", pos=[0.0, 0.0, 0.0])
    for key, kind in (("gyro", mujoco.mjtSensor.mjSENS_GYRO),
                      ("accel", mujoco.mjtSensor.mjSENS_ACCELEROMETER),
                      ("quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
                      ("vel", mujoco.mjtSensor.mjSENS_VELOCIMETER)):
        spec.add_sensor(name=f"imu_{key}", type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE,
                        objname="imu")
    return spec.compile()


def _geom_names(m: mujoco.MjModel) -> set[str]:
    return {m.geom(i).name for i in range(m.ngeom)}


class MujocoSim:
    """Args:
    mjcf_path: the scene (robot + mocap ``target``), e.g. robots/foveated_head/scene.xml.
    joint_names: the controlled head joints, in the order of q.
    lower, upper: position limits of those joints [rad or m]; the set-points stay inside.
    physics_hz: physics rate (model.opt.timestep = 1 / physics_hz).
    control_hz: the rate :meth:`step` is meant to be called at (≤ physics_hz, and a whole
        number of physics steps per tick).
    locked: joint → value [rad or m] for joints held still, not controlled (names the scene
        lacks are ignored); every other joint is locked by default (see :meth:`_load`).
    errors: kinematic model errors of the simulated head (:mod:`qp_gaze.sim.model_errors`);
        joint zero offsets make the measured q (and the set-points, which live in the same
        measured coordinates) differ from the true joint angles.
    """

    def __init__(
        self,
        mjcf_path: str | Path,
        joint_names: list[str],
        lower: np.ndarray,
        upper: np.ndarray,
        physics_hz: float,
        control_hz: float,
        locked: dict[str, float] | None = None,
        errors: ModelErrors | None = None,
        base_motion: bm.BaseMotion | None = None,
    ) -> None:
        self.joint_names = list(joint_names)
        self.lower = np.asarray(lower, float).copy()
        self.upper = np.asarray(upper, float).copy()
        self.locked = dict(locked or {})
        n = len(self.joint_names)
        if self.lower.shape != (n,) or self.upper.shape != (n,):
            raise ValueError(f"lower and upper need {n} entries, got {self.lower.shape} and "
                             f"{self.upper.shape}")
        if not physics_hz > 0 or not control_hz > 0:
            raise ValueError(f"rates must be positive: physics {physics_hz} Hz, "
                             f"control {control_hz} Hz")
        if physics_hz < control_hz:
            raise ValueError(f"physics rate {physics_hz:g} Hz is below the control rate "
                             f"{control_hz:g} Hz")
        self.physics_hz = float(physics_hz)
        self.control_hz = float(control_hz)
        self.h = 1.0 / self.physics_hz
        self._dt_steps: tuple[float, int] = (-1.0, 0)  # last dt [s] → physics steps
        self.substeps = self._substeps(1.0 / self.control_hz)

        self.base_motion = base_motion
        self.model = self._load(mjcf_path)
        self.model.opt.timestep = self.h
        if gravity_is_compensated(self.model):  # the same motion, ~15 % less work per step
            self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
        self.errors = errors or ModelErrors()
        self.joint_offset = apply_model_errors(self.model, n, self.errors)
        self.data = mujoco.MjData(self.model)
        m = self.model

        def ids(names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            qadr = np.array([m.joint(j).qposadr[0] for j in names], dtype=int)
            dadr = np.array([m.joint(j).dofadr[0] for j in names], dtype=int)
            try:
                pos = np.array([m.actuator(f"{j}_pos").id for j in names], dtype=int)
                vel = np.array([m.actuator(f"{j}_vel").id for j in names], dtype=int)
            except KeyError as exc:
                raise ValueError(f"{mjcf_path}: every joint needs actuators <joint>_pos and "
                                 f"<joint>_vel ({exc})") from None
            integrator = int(mujoco.mjtDyn.mjDYN_INTEGRATOR)
            bad = [j for j, a in zip(names, pos, strict=True)
                   if int(m.actuator_dyntype[a]) != integrator or not m.actuator_actlimited[a]
                   or not m.actuator_actearly[a]]
            if bad:
                raise ValueError(f"{mjcf_path}: the servos <joint>_pos of {bad} must be "
                                 "integrator actuators with actrange and actearly (the set-point "
                                 "is their activation); regenerate with robots/generate.py")
            return qadr, dadr, pos, vel

        self._qadr, self._dadr, self._apos, self._avel = ids(self.joint_names)
        lk = list(self._servo_locked)
        self._lqadr, self._ldadr, self._lapos, self._lavel = ids(lk)
        # every locked joint's qpos at reset (servo-held, pinned and coupled alike)
        self._reset_qadr = np.array([m.joint(j).qposadr[0] for j in self.locked], dtype=int)
        self._reset_q = np.array(list(self.locked.values()), dtype=float)
        self._act = m.actuator_actadr[self._apos].copy()
        self._lact = m.actuator_actadr[self._lapos].copy()
        # what step() touches every tick, as slices where contiguous
        self._qs, self._ps, self._vs, self._as = (
            _span(self._qadr), _span(self._apos), _span(self._avel), _span(self._act))
        self._locked_q = np.array([self.locked[j] for j in lk], dtype=float)
        self._vel_lo = m.actuator_ctrlrange[self._avel, 0].copy()
        self._vel_hi = m.actuator_ctrlrange[self._avel, 1].copy()
        self._sp0, self._ff = np.empty(n), np.empty(n)  # step's set-points and feed-forward
        # The set-points (activations, in true joint angles) stay inside the configured limits
        # shifted by the zero offsets, and inside the joint range of the MJCF.
        rng = m.actuator_actrange[self._apos]
        act_lo = np.maximum(self.lower + self.joint_offset, rng[:, 0])
        act_hi = np.minimum(self.upper + self.joint_offset, rng[:, 1])
        if np.any(act_lo > act_hi):
            raise ValueError(f"the limits [{self.lower}, {self.upper}] shifted by the joint zero "
                             f"offsets {self.joint_offset} leave the joint ranges of {mjcf_path}")
        m.actuator_actrange[self._apos, 0] = act_lo
        m.actuator_actrange[self._apos, 1] = act_hi
        self._sp_lo = act_lo - self.joint_offset  # the same limits in measured coordinates
        self._sp_hi = act_hi - self.joint_offset
        try:
            self._mocap = int(m.body_mocapid[m.body("target").id])
        except KeyError:
            self._mocap = -1
        if self._mocap < 0:
            raise ValueError(f"{mjcf_path} has no mocap body 'target'")
        self._target_geom = int(m.geom("target").id) if "target" in _geom_names(m) else -1
        try:
            self._occluder = int(m.body_mocapid[m.body("occluder").id])
        except KeyError:
            self._occluder = -1  # a scene without an occluder: occlusion is not offered
        self._occluder_park = (self.data.mocap_pos[self._occluder].copy()
                               if self._occluder >= 0 else None)
        try:
            self._board = int(m.body_mocapid[m.body("calibration_board").id])
        except KeyError:
            self._board = -1  # a scene without the chessboard: calibration is not offered
        self._board_park = (self.data.mocap_pos[self._board].copy(),
                            self.data.mocap_quat[self._board].copy()) if self._board >= 0 else None
        # Rays for visibility ignore the robot's own geoms (group 1): the camera sits inside
        # its eyeball.
        self._ray_groups = np.array([1, 0, 1, 1, 1, 1], dtype=np.uint8)
        self._ray_geom = np.array([-1], dtype=np.int32)
        self._cam_ids = {m.camera(i).name: i for i in range(m.ncam)}
        self._row_ids: dict[tuple[str, ...], np.ndarray] = {}  # camera_view's ids and rays
        self._ray_vec: dict[tuple[str, ...], np.ndarray] = {}

        if base_motion is not None:
            self._bq = np.array([m.joint(j).qposadr[0] for j in bm.JOINTS], dtype=int)
            self._bd = np.array([m.joint(j).dofadr[0] for j in bm.JOINTS], dtype=int)
            self._barm = m.dof_armature[self._bd].copy()
            self._hd = np.setdiff1d(np.arange(m.nv), self._bd)  # every other dof
            self._acc, self._Ma = np.zeros(m.nv), np.zeros(m.nv)
            self._base_body = int(m.body("base_link").id)
            self._imu = {k: (int(m.sensor_adr[m.sensor(f"imu_{k}").id]),
                             int(m.sensor_dim[m.sensor(f"imu_{k}").id]))
                         for k in ("gyro", "accel", "quat", "vel")}
        self.nonfinite_commands = 0
        self._steps = 0
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._stale = False  # derived positions (xpos, cam_xpos) lag qpos after mj_step
        self.reset(np.clip(np.zeros(n), self.lower, self.upper))

    # ------------------------------------------------------------------ joints

    def _load(self, mjcf_path: str | Path) -> mujoco.MjModel:
        """Load the scene and sort its hinge and slide joints: controlled (``joint_names``),
        coupled (``joint1`` of an active joint equality: MJCF's mimic, moved by its leader),
        locked — by their servos ``<joint>_pos``/``<joint>_vel`` if the MJCF has them, else
        pinned by a joint equality added here — and, for every other joint, locked by default
        at its reference position clipped into its range (:attr:`default_locked`). Joints of
        ``locked`` the scene does not have are ignored (a URDF may describe more robot)."""
        m = (mujoco.MjModel.from_xml_path(str(mjcf_path)) if self.base_motion is None
             else _with_moving_base(mjcf_path))
        hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        all_joints = [m.joint(i).name for i in range(m.njnt)
                      if int(m.jnt_type[i]) in hinge_slide]
        for name in self.joint_names:
            if name not in all_joints:
                raise ValueError(f"{name!r} is not a hinge or slide joint of {mjcf_path} "
                                 f"(joints: {all_joints})")
        both = sorted(set(self.joint_names) & set(self.locked))
        if both:
            raise ValueError(f"joints both controlled and locked: {both}")
        joint_eq = int(mujoco.mjtEq.mjEQ_JOINT)
        self.coupled = {m.joint(int(m.eq_obj1id[i])).name: i for i in range(m.neq)
                        if int(m.eq_type[i]) == joint_eq and m.eq_active0[i]}
        steered = sorted(set(self.joint_names) & set(self.coupled))
        if steered:
            raise ValueError(f"{mjcf_path}: controlled joints {steered} are coupled to others "
                             "by joint equalities (mimic); control independent joints only")
        locked = {j: float(v) for j, v in self.locked.items() if j in all_joints}
        #: joints neither controlled, nor locked, nor coupled → their value (qpos0, clipped)
        self.default_locked = {}
        for name in all_joints:
            if (name in self.joint_names or name in locked or name in self.coupled
                    or (self.base_motion is not None and name in bm.JOINTS)):
                continue
            j = m.joint(name)
            value = float(m.qpos0[j.qposadr[0]])
            if m.jnt_limited[j.id]:
                value = float(np.clip(value, *m.jnt_range[j.id]))
            self.default_locked[name] = locked[name] = value
        self.locked = locked

        def has_servo(j: str) -> bool:
            names = {m.actuator(i).name for i in range(m.nu)}
            return f"{j}_pos" in names and f"{j}_vel" in names

        self._servo_locked = [j for j in locked if j not in self.coupled and has_servo(j)]
        self.pinned = [j for j in locked if j not in self.coupled and not has_servo(j)]
        if not self.pinned:
            return m
        spec = mujoco.MjSpec.from_file(str(mjcf_path))
        for name in self.pinned:  # joint1 − its qpos0 = data[0]: held at the locked value
            eq = spec.add_equality()
            eq.type, eq.name1, eq.name = mujoco.mjtEq.mjEQ_JOINT, name, f"qp_gaze_lock_{name}"
            eq.data[:5] = [locked[name] - float(m.qpos0[m.joint(name).qposadr[0]]), 0, 0, 0, 0]
            eq.solref = [2.0 * self.h, 1.0]  # as stiff as the time step allows
        return spec.compile()

    def _follow_couplings(self) -> None:
        """Put each coupled joint where its equality holds it: joint1 − ref1 = Σ aₖ·(joint2 −
        ref2)ᵏ (ref: qpos0), so that a reset starts consistent."""
        m, d = self.model, self.data
        for i in self.coupled.values():
            a = m.eq_data[i][:5]
            q1 = m.jnt_qposadr[m.eq_obj1id[i]]
            if m.eq_obj2id[i] < 0:
                d.qpos[q1] = m.qpos0[q1] + a[0]
                continue
            q2 = m.jnt_qposadr[m.eq_obj2id[i]]
            x = d.qpos[q2] - m.qpos0[q2]
            d.qpos[q1] = m.qpos0[q1] + sum(a[k] * x ** k for k in range(5))

    # ------------------------------------------------------------------ state

    @property
    def q(self) -> np.ndarray:
        """Measured head joint positions (true angle − zero offset), in ``joint_names`` order."""
        return self.data.qpos[self._qs] - self.joint_offset

    @property
    def qvel(self) -> np.ndarray:
        """Measured head joint velocities."""
        return self.data.qvel[self._dadr].copy()

    @property
    def effort(self) -> np.ndarray:
        """The servos' joint torques (forces for slide joints) [N·m or N], both actuators."""
        return self.data.qfrc_actuator[self._dadr].copy()

    @property
    def locked_q(self) -> np.ndarray:
        """Measured positions of the locked joints, in ``locked`` order."""
        return self.data.qpos[self._lqadr].copy()

    @property
    def setpoint(self) -> np.ndarray:
        """The servos' position set-points in measured coordinates [rad or m] (the
        activations of the ``<joint>_pos`` actuators minus the zero offsets)."""
        return self.data.act[self._as] - self.joint_offset

    @property
    def time(self) -> float:
        return self._steps * self.h

    @property
    def target(self) -> np.ndarray:
        return self.data.mocap_pos[self._mocap].copy()

    def reset(self, q: np.ndarray) -> None:
        """Put the head at q (clipped to the limits), at rest, with the servos holding it."""
        q = np.clip(np.asarray(q, float), self.lower, self.upper)
        d = self.data
        mocap_pos, mocap_quat = d.mocap_pos.copy(), d.mocap_quat.copy()
        mujoco.mj_resetData(self.model, d)
        d.mocap_pos[:], d.mocap_quat[:] = mocap_pos, mocap_quat
        d.qpos[self._qadr] = q + self.joint_offset
        d.qpos[self._reset_qadr] = self._reset_q
        self._follow_couplings()
        d.act[self._act] = np.clip(q + self.joint_offset, self.model.actuator_actrange[
            self._apos, 0], self.model.actuator_actrange[self._apos, 1])
        d.act[self._lact] = self._locked_q
        d.ctrl[:] = 0.0  # set-point rates and feed-forward: at rest
        self._steps = 0
        self._drive_base()
        mujoco.mj_forward(self.model, d)
        self._stale = False

    def hold(self) -> None:
        """Hold still where the head is: every set-point to the measured position, rates and
        feed-forward 0 (a robot's watchdog stop; the next :meth:`step` moves on from here)."""
        d, rng = self.data, self.model.actuator_actrange[self._apos]
        d.act[self._act] = np.clip(d.qpos[self._qadr], rng[:, 0], rng[:, 1])
        d.ctrl[self._ps] = 0.0
        d.ctrl[self._vs] = 0.0

    def set_target(self, r: np.ndarray) -> None:
        """Move the mocap body ``target`` to r [m] (world)."""
        self.data.mocap_pos[self._mocap] = np.asarray(r, float)
        self._stale = True

    @property
    def has_occluder(self) -> bool:
        return self._occluder >= 0

    def set_occluder(self, p: np.ndarray | None) -> None:
        """Put the mocap body ``occluder`` at p [m] (world), or park it out of sight (None)."""
        if self._occluder < 0:
            raise ValueError("this scene has no mocap body 'occluder'")
        self.data.mocap_pos[self._occluder] = (self._occluder_park if p is None
                                               else np.asarray(p, float))
        self._stale = True

    def occlude(self, r: np.ndarray, cameras: list[str] | tuple[str, ...]) -> None:
        """Stand the occluder halfway between the mean position of ``cameras`` and the point
        r [m] (world)."""
        mid = np.mean([self.camera_pose(c)[1] for c in cameras], axis=0)
        self.set_occluder(mid + 0.5 * (np.asarray(r, float) - mid))

    @property
    def has_board(self) -> bool:
        """Whether the scene has the calibration chessboard (mocap body ``calibration_board``)."""
        return self._board >= 0

    def set_board(self, pose: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Put the chessboard at pose (R_wb, p_wb) (world ← board frame, see
        :mod:`qp_gaze.calibration.board`), or park it out of sight (None)."""
        if self._board < 0:
            raise ValueError("this scene has no mocap body 'calibration_board' (regenerate it "
                             "with robots/generate.py)")
        if pose is None:
            self.data.mocap_pos[self._board], self.data.mocap_quat[self._board] = self._board_park
        else:
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[0], float).reshape(-1))
            self.data.mocap_pos[self._board] = np.asarray(pose[1], float)
            self.data.mocap_quat[self._board] = quat
        self._stale = True

    def target_visible(self, camera: str) -> bool:
        """Whether the line of sight from ``camera`` to the target centre is free (MuJoCo ray
        cast against the scene, the robot's own geoms excepted)."""
        self._sync()
        cam = self._camera_id(camera)
        p = self.data.cam_xpos[cam]
        v = self.data.mocap_pos[self._mocap] - p
        self._ray_geom[0] = -1
        dist = mujoco.mj_ray(self.model, self.data, p, v, self._ray_groups, 1, -1,
                             self._ray_geom)
        return dist < 0 or int(self._ray_geom[0]) == self._target_geom

    # ------------------------------------------------------------------ stepping

    def _substeps(self, dt: float) -> int:
        if dt == self._dt_steps[0]:
            return self._dt_steps[1]
        k = round(dt * self.physics_hz)
        if k < 1 or abs(dt - k * self.h) > STEP_TOL_S:
            raise ValueError(
                f"dt = {dt!r} s (control rate {1.0 / dt if dt > 0 else float('inf'):g} Hz) is "
                f"not a whole number of physics steps of {self.h!r} s (physics rate "
                f"{self.physics_hz:g} Hz)")
        self._dt_steps = (dt, k)
        return k

    def step(self, qdot: np.ndarray, dt: float) -> np.ndarray:
        """Advance dt [s] (a whole number of physics steps) at commanded joint velocities qdot
        [rad/s or m/s]; returns the measured q. Non-finite entries of qdot are taken as 0 and
        counted."""
        qdot = np.array(qdot, dtype=float).reshape(len(self.joint_names))
        k = self._substeps(dt)
        d, h = self.data, self.h
        sp0, ff = self._sp0, self._ff
        bad, split = _plan_tick(qdot, d.act[self._as], self.joint_offset, self._sp_lo,
                                self._sp_hi, self._vel_lo, self._vel_hi, k * h, sp0, ff)
        self.nonfinite_commands += bad
        d.ctrl[self._ps] = qdot  # MuJoCo ramps the set-points: act += q̇·h, clamped
        if split:
            self._step_into_limits(qdot, sp0, k)
        else:  # feed-forward constant over the tick: one call, MuJoCo ramps the set-points
            d.ctrl[self._vs] = ff
            self._physics(k)
        self._steps += k
        self._stale = True
        return self.q

    def _step_into_limits(self, qdot: np.ndarray, sp0: np.ndarray, k: int) -> None:
        """A tick in which some set-point runs into (or sits on) a limit: the feed-forward of
        each physics step is the set-point's actual rate — q̇ while free, the remainder in the
        step that reaches the limit, 0 on it — stepped in runs of equal feed-forward."""
        h = self.h
        steps = np.arange(0, k + 1)[:, None] * h
        free_ramp = sp0 + steps * qdot  # (k + 1) × n
        ramp = np.clip(free_ramp, self._sp_lo, self._sp_hi)
        ff = np.diff(ramp, axis=0) / h
        inside = (free_ramp >= self._sp_lo) & (free_ramp <= self._sp_hi)
        ff = np.where(inside[:-1] & inside[1:], qdot, ff)  # exactly q̇ while free
        ff = np.clip(ff, self._vel_lo, self._vel_hi)
        d, avel = self.data, self._avel
        j = 0
        while j < k:
            run = 1
            while j + run < k and np.array_equal(ff[j + run], ff[j]):
                run += 1
            d.ctrl[avel] = ff[j]
            self._physics(run)
            j += run

    def _physics(self, nstep: int) -> None:
        """nstep physics steps (the base driven before each one, when it moves)."""
        m, d = self.model, self.data
        if self.base_motion is None:
            mujoco.mj_step(m, d, nstep=nstep)
            return
        for _ in range(nstep):
            self._drive_base()
            mujoco.mj_step(m, d)
        self._drive_base()  # the base exactly on its motion at the tick's end

    def _drive_base(self) -> None:
        """Put the base joints on the motion at the data's time: position, velocity, and the
        force that gives them its acceleration (the armature dominates their inertia)."""
        if self.base_motion is None:
            return
        d = self.data
        q, qd, qdd = self.base_motion.state(d.time)
        d.qpos[self._bq] = q
        d.qvel[self._bd] = qd
        d.qfrc_applied[self._bd] = self._barm * qdd
        if self.base_motion.compensate_acceleration:  # (M·a_b) on the head's dofs: the base's
            a = self._acc  # linear acceleration, cancelled as gravity is (sim/base_motion.py)
            a[self._bd[:3]] = qdd[:3]
            mujoco.mj_mulM(self.model, d, self._Ma, a)
            d.qfrc_applied[self._hd] = self._Ma[self._hd]
        self._stale = True

    # ------------------------------------------------------------------ the base and its IMU

    @property
    def base_moving(self) -> bool:
        return self.base_motion is not None

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(R_wb, p_wb): world ← base (``base_link``) at the current state; identity on a
        fixed base."""
        if self.base_motion is None:
            return np.eye(3), np.zeros(3)
        self._sync()
        b = self._base_body
        return self.data.xmat[b].reshape(3, 3).copy(), self.data.xpos[b].copy()

    def imu_raw(self) -> dict[str, np.ndarray]:
        """The IMU's exact readings at the current state, in the base frame: ``gyro`` ω
        [rad/s], ``accel`` specific force [m/s²], ``quat`` the base orientation (w, x, y, z)
        in the world, ``vel`` the base origin's linear velocity [m/s]."""
        if self.base_motion is None:
            raise ValueError("a fixed base has no IMU (base_motion.kind: fixed)")
        mujoco.mj_forward(self.model, self.data)
        self._stale = False
        sd = self.data.sensordata
        return {k: sd[a:a + n].copy() for k, (a, n) in self._imu.items()}

    # ------------------------------------------------------------------ cameras

    def _sync(self) -> None:
        if self._stale:
            update_derived(self.model, self.data)
            self._stale = False

    def render_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of what a rendered image depends on: (qpos, mocap_pos, mocap_quat) — a
        process mirroring this sim (same model) renders the same pixels from them."""
        d = self.data
        return d.qpos.copy(), d.mocap_pos.copy(), d.mocap_quat.copy()

    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_wc, p_wc): world ← optical frame (OpenCV: +z forward, +x right, +y down) of the
        MuJoCo camera ``name`` at the current state."""
        self._sync()
        cam = self._camera_id(name)
        R = self.data.cam_xmat[cam].reshape(3, 3) * _FLIP_COLUMNS  # = xmat · FLIP
        return R, self.data.cam_xpos[cam].copy()

    def camera_view(self, names: tuple[str, ...], out: np.ndarray) -> int:
        """:meth:`camera_pose` of the cameras ``names`` as the rows of ``out`` (n × 12: R
        row-major, then p), and which of them see the target (:meth:`target_visible`, bit i for
        camera i) — what a perception frame asks, in one call."""
        self._sync()
        ids = self._row_ids.get(names)
        if ids is None:
            ids = self._row_ids[names] = np.array([self._camera_id(n) for n in names], int)
            self._ray_vec[names] = np.empty((len(names), 3))
        vec = self._ray_vec[names]
        d = self.data
        _camera_rows(d.cam_xmat, d.cam_xpos, d.mocap_pos[self._mocap], ids, out, vec)
        m, geom, groups = self.model, self._ray_geom, self._ray_groups
        mask = 0
        for i in range(len(names)):
            geom[0] = -1
            dist = mujoco.mj_ray(m, d, out[i, 9:], vec[i], groups, 1, -1, geom)
            if dist < 0 or int(geom[0]) == self._target_geom:
                mask |= 1 << i
        return mask

    def camera_intrinsics(self, name: str) -> PinholeCamera:
        """The intrinsics [px] the camera ``name`` renders with (intrinsics errors included):
        ground truth, like :meth:`camera_pose`."""
        return camera_intrinsics(self.model, self._camera_id(name))

    def _camera_id(self, name: str) -> int:
        try:
            return self._cam_ids[name]
        except KeyError:
            raise ValueError(f"no camera {name!r} in the scene (cameras: "
                             f"{sorted(self._cam_ids)})") from None

    def render(self, camera: str, width: int = 640, height: int = 480,
               skybox: bool = True) -> np.ndarray:
        """RGB image (height × width × 3, uint8) of camera ``camera``: no shadows, no
        reflections, no multisampling; ``skybox=False`` (perception) leaves the sky flat, which
        saves a third of the time on a software renderer."""
        self._sync()
        key = (int(width), int(height))
        renderer = self._renderers.get(key)
        if renderer is None:
            try:
                renderer = make_renderer(self.model, *key)
            except Exception as exc:  # no usable OpenGL platform in this process
                raise RenderError(gl.describe_failure(exc)) from exc
            self._renderers[key] = renderer
        return render_camera(renderer, self.data, camera, skybox)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def __enter__(self) -> MujocoSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
