"""HeadModel: any URDF head plus the paper's virtual mechanism.

The virtual mechanism (Omrčen & Ude, II-B): one virtual *prismatic* joint per foveal camera,
along its optical axis, whose tip must touch the 3-D target. Gaze control then becomes a plain
position task on the tips. We append those joints to the URDF text (so pinocchio and placo load
the same augmented robot, kinematics only: :mod:`qp_gaze.urdf`), lock every joint the ``robot:``
section does not control (at its ``locked`` value, or by default at its neutral value clipped
into its range), and order the configuration as

    q = [q_head (the YAML's ``joints``, in that order), l_virtual (one per eye, in eye order)]

Positions are in metres, angles in radians; Jacobians are position-only, world-aligned (3 × n).
"""

from __future__ import annotations

import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from qp_gaze.calibration.apply import Calibration, virtual_axes
from qp_gaze.camera import PinholeCamera, project
from qp_gaze.config import LimitsConfig, RobotConfig
from qp_gaze.errors import ModelError, one_line
from qp_gaze.kernels.chain import Chain
from qp_gaze.urdf import kinematics_only, locked_values, movable_joints

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@contextmanager
def _c_stderr() -> Iterator[list[str]]:
    """Collect what C and C++ code writes to file descriptor 2 meanwhile (the list gets one
    string when the block ends; it stays empty if fd 2 cannot be redirected)."""
    printed: list[str] = []
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield printed
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield printed
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            printed.append(tmp.read().decode("utf-8", errors="replace"))


@dataclass(frozen=True)
class Eye:
    """One eye: its foveal camera (which carries the virtual link) and, optionally, a wide one."""

    name: str
    narrow: str
    wide: str | None
    virtual_joint: str
    tip_frame: str


def augment_urdf(
    urdf_text: str,
    eyes: list[tuple[str, str]],
    axis: tuple[float, float, float],
    length_m: tuple[float, float],
    speed_m_s: float,
    source: str = "urdf",
    eye_axes: dict[str, tuple[float, float, float]] | None = None,
) -> str:
    """Return URDF text with one virtual prismatic joint + tip link per ``(eye, camera_link)``.

    The joint is named ``<eye>_virtual`` and its child link ``<eye>_tip``; it starts at the
    camera frame's origin and slides along ``axis`` (in the camera frame), or along
    ``eye_axes[eye]`` where given.
    """
    root = ET.fromstring(urdf_text)
    links = {link.get("name") for link in root.iter("link")}
    joints = {j.get("name") for j in root.iter("joint")}
    for eye, cam in eyes:
        if cam not in links:
            raise ModelError(
                source, "eyes", f"camera frame {cam!r} is not a link of the URDF "
                f"(links: {', '.join(sorted(n for n in links if n))})"
            )
        for new in (f"{eye}_virtual", f"{eye}_tip"):
            if new in joints or new in links:
                raise ModelError(source, "eyes", f"the URDF already has {new!r}; rename the eye")
        ET.SubElement(root, "link", name=f"{eye}_tip")
        j = ET.SubElement(root, "joint", name=f"{eye}_virtual", type="prismatic")
        ET.SubElement(j, "parent", link=cam)
        ET.SubElement(j, "child", link=f"{eye}_tip")
        ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
        ax = (eye_axes or {}).get(eye, axis)
        ET.SubElement(j, "axis", xyz=" ".join(repr(float(a)) for a in ax))
        ET.SubElement(
            j, "limit", lower=repr(float(length_m[0])), upper=repr(float(length_m[1])),
            effort="0", velocity=repr(float(speed_m_s)),
        )
    return ET.tostring(root, encoding="unicode")


class HeadModel:
    """Kinematics of a head with virtual links: FK, tip Jacobians, limits, projection.

    Call :meth:`update` with q once per tick; the accessors then read the cached kinematics
    (after :meth:`defer_update`, the first accessor runs the update).
    """

    def __init__(
        self,
        urdf: str | Path,
        joints: list[str],
        eyes: list[tuple[str, str, str | None]],
        cameras: dict[str, PinholeCamera],
        optical_axis: tuple[float, float, float] = (0.0, 0.0, 1.0),
        virtual_length_m: tuple[float, float] = (0.05, 10.0),
        virtual_speed_m_s: float = 20.0,
        locked: dict[str, float] | None = None,
        rest: dict[str, float] | None = None,
        position_limits_rad: dict[str, tuple[float, float]] | None = None,
        velocity_limits_rad_s: dict[str, float] | None = None,
        deceleration_limits_rad_s2: dict[str, float] | None = None,
        stop_margin_rad: float = 0.0,
        deceleration_rad_s2: dict[str, float] | None = None,
        servo_lag_s: dict[str, float] | None = None,
        servo_deflection_rad: dict[str, float] | None = None,
        source: str | None = None,
        eye_joints: list[str] | None = None,
        calibration: Calibration | None = None,
    ) -> None:
        src = source or str(urdf)
        locked = dict(locked or {})
        urdf = Path(urdf)
        if not urdf.is_file():
            raise ModelError(src, "urdf", f"file {str(urdf)!r} does not exist")
        if not 1 <= len(eyes) <= 2:
            raise ModelError(src, "eyes", f"give one or two eyes, got {len(eyes)}")
        self.eyes = [Eye(n, nar, wide, f"{n}_virtual", f"{n}_tip") for n, nar, wide in eyes]
        self.calibration = calibration
        self.cameras = (calibration.apply_to_cameras(dict(cameras)) if calibration is not None
                        else dict(cameras))
        for eye in self.eyes:
            for role, cam in (("narrow", eye.narrow), ("wide", eye.wide)):
                if cam is not None and cam not in self.cameras:
                    raise ModelError(src, f"cameras.{cam}", f"{role} camera of eye "
                                     f"{eye.name!r} has no intrinsics")
        self.eye_axes = {e.name: tuple(float(a) for a in optical_axis) for e in self.eyes}
        try:
            text = urdf.read_text(encoding="utf-8")
            if calibration is not None:
                text = calibration.apply_to_urdf(text, list(joints))
                # each virtual link along its narrow camera's ray through the image centre
                # (no longer the principal point), the eyes' vertical disparity shared
                # (qp_gaze.calibration.apply.virtual_axes)
                self.eye_axes = virtual_axes(text, [(e.name, e.narrow) for e in self.eyes],
                                             self.cameras)
            text = augment_urdf(
                text, [(e.name, e.narrow) for e in self.eyes], optical_axis, virtual_length_m,
                virtual_speed_m_s, src, self.eye_axes,
            )
        except ET.ParseError as exc:
            raise ModelError(src, "urdf", f"{urdf} is not valid URDF/XML: {exc}") from exc
        root = kinematics_only(ET.fromstring(text))
        # The augmented URDF without visual and collision geometry: what pinocchio and placo
        # load (the meshes of a real robot are often not on the machine; kinematics suffice).
        self.urdf_text = ET.tostring(root, encoding="unicode")
        with _c_stderr() as printed:  # urdfdom prints why a URDF fails; pinocchio says less
            try:
                full = pin.buildModelFromXML(self.urdf_text)
            except Exception as exc:
                failure = exc
            else:
                failure = None
        if failure is not None:
            why = " ".join(printed[0].split()) if printed else ""
            raise ModelError(src, "urdf", f"pinocchio cannot build a model from {urdf}: "
                             f"{one_line(failure)}" + (f" ({why})" if why else "")) from failure
        if printed and printed[0]:
            sys.stderr.write(printed[0])  # warnings of a URDF that loads: shown as they were

        virtual = {e.virtual_joint for e in self.eyes}
        movable = {n: j for n, j in movable_joints(root).items() if n not in virtual}
        for i, name in enumerate(joints):
            if name not in movable:
                raise ModelError(src, f"joints.{i}", f"{name!r} is not a movable joint of the "
                                 f"URDF (movable: {', '.join(sorted(movable))})")
            if movable[name].kind == "continuous":
                raise ModelError(src, f"joints.{i}", f"{name!r} is continuous; qp_gaze needs "
                                 "limits: make it revolute in the URDF")
        for name in locked:
            if name not in movable:
                raise ModelError(src, f"locked.{name}", "not a movable joint of the URDF")
        #: every joint held still, explicit ``locked`` values and defaults [rad or m]
        self.locked, defaults = locked_values(movable, list(joints), locked, src)
        #: the joints locked by default (not controlled, no value under ``locked``) → value
        self.default_locked = {n: self.locked[n] for n in defaults}

        q_ref = pin.neutral(full)
        lock_ids = []
        for name, value in self.locked.items():
            jid = full.getJointId(name)
            iq = full.joints[jid].idx_q
            if full.joints[jid].nq == 2:  # continuous: (cos, sin) of the angle
                q_ref[iq:iq + 2] = np.cos(value), np.sin(value)
            else:
                q_ref[iq] = value
            lock_ids.append(jid)
        self.pin_model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
        self.pin_data = self.pin_model.createData()
        m = self.pin_model

        self.joint_names = list(joints)
        self.names = self.joint_names + [e.virtual_joint for e in self.eyes]
        self.n_joints = len(self.joint_names)
        self.nq = len(self.names)
        ids = [m.getJointId(n) for n in self.names]
        self._iq = np.array([m.joints[i].idx_q for i in ids])
        self._iv = np.array([m.joints[i].idx_v for i in ids])
        self._q_pin = pin.neutral(m)
        self.lower = m.lowerPositionLimit[self._iq].copy()
        self.upper = m.upperPositionLimit[self._iq].copy()
        self.velocity_limit = m.velocityLimit[self._iv].copy()
        for name, (lo, hi) in (position_limits_rad or {}).items():
            i = self._index(name, src, "limits.position_rad")
            if not self.lower[i] <= lo < hi <= self.upper[i]:
                raise ModelError(src, f"limits.position_rad.{name}", f"[{lo}, {hi}] must be a "
                                 f"non-empty range inside the URDF's [{self.lower[i]}, "
                                 f"{self.upper[i]}]")
            self.lower[i], self.upper[i] = lo, hi
        for name, v in (velocity_limits_rad_s or {}).items():
            i = self._index(name, src, "limits.velocity_rad_s")
            self.velocity_limit[i] = min(v, self.velocity_limit[i])
        if np.any(self.velocity_limit <= 0):
            bad = [n for n, v in zip(self.names, self.velocity_limit, strict=True) if v <= 0]
            raise ModelError(src, "urdf", f"joints without a velocity limit: {bad}")
        #: the braking deceleration of each entry [rad/s² or m/s²] (inf: no braking bound —
        #: joints the robot file does not list, and the virtual lengths, the loop's own state)
        #: and its servo's response lag [s]: see qp_gaze.kernels.safety.velocity_bounds.
        #: The robot file describes every servo (those of joints not controlled are unused).
        self.deceleration_limit = np.full(self.nq, np.inf)
        self.servo_lag = np.zeros(self.nq)
        deflection = np.zeros(self.nq)
        for key, values, out in (("deceleration_rad_s2", deceleration_rad_s2,
                                  self.deceleration_limit),
                                 ("servo_lag_s", servo_lag_s, self.servo_lag),
                                 ("servo_deflection_rad", servo_deflection_rad, deflection)):
            for name, v in (values or {}).items():
                if name not in movable and name not in self.joint_names:
                    raise ModelError(src, f"{key}.{name}", "not a movable joint of the URDF")
                if name in self.joint_names:
                    out[self.joint_names.index(name)] = float(v)
        for name, v in (deceleration_limits_rad_s2 or {}).items():
            i = self._index(name, src, "limits.deceleration_rad_s2")
            if i >= self.n_joints:
                raise ModelError(src, f"limits.deceleration_rad_s2.{name}",
                                 "a virtual length has no servo")
            self.deceleration_limit[i] = min(float(v), self.deceleration_limit[i])
        #: how far inside its limits each head joint brakes to stop [rad] (0: the virtual
        #: lengths) — qp_gaze.kernels.safety.velocity_bounds: limits.stop_margin_rad, or the
        #: robot file's servo deflection where that is larger (how far the others' motion can
        #: push the joint's servo holding still: room it must leave before a limit)
        self.stop_margin = np.zeros(self.nq)
        self.stop_margin[:self.n_joints] = np.maximum(float(stop_margin_rad),
                                                      deflection[:self.n_joints])
        narrow = [n for i, n in enumerate(self.joint_names)
                  if self.upper[i] - self.lower[i] <= 2.0 * self.stop_margin[i]]
        if narrow:
            margins = {n: float(self.stop_margin[self.joint_names.index(n)]) for n in narrow}
            raise ModelError(src, "limits.stop_margin_rad", f"{stop_margin_rad} rad (or the "
                             f"robot file's servo_deflection_rad where larger: {margins}) "
                             f"leaves no range to {narrow}: must be below half of their range")

        self.rest = np.zeros(self.nq)
        self.rest[self.n_joints:] = 1.0
        for name, value in (rest or {}).items():
            self.rest[self._index(name, src, "rest")] = value
        self.rest = np.clip(self.rest, self.lower, self.upper)
        # eye joints (turn the cameras in the head) and the neck (every other head joint)
        # a locked eye joint does not move: it is no eye joint of the controller
        self.eye_joints = [n for n in (eye_joints or []) if n not in self.locked]
        for k, name in enumerate(eye_joints or []):
            if name not in self.joint_names and name not in self.locked:
                raise ModelError(src, f"eye_joints.{k}", f"{name!r} is not a controlled joint "
                                 f"({self.joint_names})")
        self.eye_index = np.array([self.names.index(n) for n in self.eye_joints], dtype=np.int64)
        self.neck_joints = [n for n in self.joint_names if n not in self.eye_joints]
        self.neck_index = np.array([self.names.index(n) for n in self.neck_joints],
                                   dtype=np.int64)

        frame_names = [f.name for f in m.frames]
        for eye in self.eyes:
            for cam in (eye.narrow, eye.wide):
                if cam is not None and cam not in frame_names:
                    raise ModelError(src, "eyes", f"camera frame {cam!r} not in the URDF")
        self._tip_fid = [m.getFrameId(e.tip_frame) for e in self.eyes]
        self._narrow_fid = [m.getFrameId(e.narrow) for e in self.eyes]
        # the narrow cameras' centres and the tips — the gaze state's per-tick read — compiled
        # (chain rows: the centres, then the tips): at a deferred q no pinocchio update is
        # needed for them. None for a joint the compiled chain does not handle (continuous).
        try:
            self._eye_chain: Chain | None = Chain.from_pinocchio(
                m, {n: i for i, n in enumerate(self.names)}, self._narrow_fid + self._tip_fid)
        except ValueError:
            self._eye_chain = None
        self._cam_fid = {c: m.getFrameId(c) for c in self.cameras if c in frame_names}
        # Per-tick buffers of the fast accessors (filled in place, see tips_and_jacobian).
        self._oMf = self.pin_data.oMf
        self._tips_buf = np.empty(3 * len(self.eyes))
        # Fortran order, as pinocchio's Jacobians (and so the stacked ones) come: the BLAS
        # products JᵀJ, Jᵀb then take the same code path and give the same bits.
        self._jac_buf = np.empty((3 * len(self.eyes), self.nq), order="F")
        self.q = self.rest.copy()
        self._deferred: np.ndarray | None = None
        self.update(self.q)

    # ------------------------------------------------------------------ construction helpers

    @classmethod
    def from_config(cls, robot: RobotConfig, limits: LimitsConfig | None = None,
                    source: str | None = None, calibration: Calibration | None = None
                    ) -> HeadModel:
        """Build from a validated ``robot:`` section (and optional narrower ``limits:``), with
        a calibration's corrections applied if one is given."""
        return cls(
            urdf=robot.urdf,
            joints=robot.joints,
            eyes=[(e.name, e.narrow, e.wide) for e in robot.eyes],
            cameras={k: PinholeCamera.from_config(v) for k, v in robot.cameras.items()},
            optical_axis=robot.optical_axis,
            virtual_length_m=robot.virtual_length_m,
            virtual_speed_m_s=robot.virtual_speed_m_s,
            locked=robot.locked,
            rest=robot.rest,
            position_limits_rad=dict(limits.position_rad) if limits else None,
            velocity_limits_rad_s=dict(limits.velocity_rad_s) if limits else None,
            deceleration_limits_rad_s2=dict(limits.deceleration_rad_s2) if limits else None,
            stop_margin_rad=limits.stop_margin_rad if limits else 0.0,
            deceleration_rad_s2=robot.deceleration_rad_s2,
            servo_lag_s=robot.servo_lag_s,
            servo_deflection_rad=robot.servo_deflection_rad,
            source=source,
            eye_joints=robot.eye_joints,
            calibration=calibration,
        )

    def _index(self, name: str, src: str, key: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ModelError(src, f"{key}.{name}", f"unknown joint; controlled joints are "
                             f"{self.names}") from None

    def index(self, name: str) -> int:
        """Index of a controlled (or virtual) joint in q."""
        return self._index(name, "model", "joint")

    # ------------------------------------------------------------------ kinematics

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics and joint Jacobians at q (length :attr:`nq`)."""
        self._deferred = None
        self.q = np.asarray(q, dtype=float)
        self._q_pin[self._iq] = self.q
        pin.computeJointJacobians(self.pin_model, self.pin_data, self._q_pin)
        pin.updateFramePlacements(self.pin_model, self.pin_data)

    def defer_update(self, q: np.ndarray) -> None:
        """Move the model to q (a copy) but run pinocchio only when an accessor needs it: the
        compiled control tick computes its own kinematics, and most ticks nobody else asks."""
        self.q = self._deferred = q.copy() if type(q) is np.ndarray and q.dtype == float \
            else np.array(q, dtype=float)

    def _sync(self) -> None:
        if self._deferred is not None:
            self.update(self._deferred)

    def tips_and_jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tips` and :meth:`tips_jacobian` at the last :meth:`update`, written into two
        buffers the model owns (the controllers' per-tick path: no allocation, no stacking).

        The arrays are overwritten by the next call; copy them to keep them.
        """
        self._sync()
        x, J = self._tips_buf, self._jac_buf
        oMf, pm, pd, iv = self._oMf, self.pin_model, self.pin_data, self._iv
        for k, fid in enumerate(self._tip_fid):
            x[3 * k:3 * k + 3] = oMf[fid].translation
            J[3 * k:3 * k + 3] = pin.getFrameJacobian(pm, pd, fid, _LWA)[:3, iv]
        return x, J

    def virtual_axis(self, eye: int) -> np.ndarray:
        """Unit direction of eye ``eye``'s virtual link in its narrow camera's optical frame."""
        return np.array(self.eye_axes[self.eyes[eye].name])

    @property
    def tip_frame_ids(self) -> list[int]:
        """pinocchio frame ids of the virtual tips, in eye order."""
        return list(self._tip_fid)

    def tip_position(self, eye: int) -> np.ndarray:
        """World position [m] of eye ``eye``'s virtual tip, x_vm."""
        self._sync()
        return self.pin_data.oMf[self._tip_fid[eye]].translation.copy()

    def tip_jacobian(self, eye: int) -> np.ndarray:
        """∂x_vm/∂q (3 × nq), world-aligned."""
        self._sync()
        J = pin.getFrameJacobian(self.pin_model, self.pin_data, self._tip_fid[eye], _LWA)
        return J[:3, self._iv]

    def tips(self) -> np.ndarray:
        """All tip positions stacked, shape (3·n_eyes,)."""
        self._sync()
        x = np.empty(3 * len(self.eyes))
        for k, fid in enumerate(self._tip_fid):
            x[3 * k:3 * k + 3] = self._oMf[fid].translation
        return x

    def eye_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(narrow camera centres, virtual tips) [m], world, shape (n_eyes, 3) each: where each
        eye is and where it looks (the gaze state's per-tick read; no Jacobians). After
        :meth:`defer_update` (the compiled control tick), from the compiled chain at that q
        (pinocchio's numbers to 1e-12; its update stays deferred); else pinocchio's frames."""
        if self._deferred is not None and self._eye_chain is not None:
            n = len(self.eyes)
            points = np.empty((2 * n, 3))
            self._eye_chain.tip_points(self._deferred, points)
            return points[:n], points[n:]
        self._sync()
        oMf = self._oMf
        centres = np.array([oMf[f].translation for f in self._narrow_fid])
        tips = np.array([oMf[f].translation for f in self._tip_fid])
        return centres, tips

    def tips_jacobian(self) -> np.ndarray:
        """All tip Jacobians stacked, shape (3·n_eyes, nq)."""
        return self.tips_and_jacobian()[1].copy(order="F")

    def frame_id(self, name: str) -> int:
        """pinocchio id of frame ``name`` (a link, joint or the virtual tips); ValueError if
        the model has none of that name."""
        fid = self.pin_model.getFrameId(name)
        if fid >= len(self.pin_model.frames):
            raise ValueError(f"{name!r} is not a frame of the model")
        return fid

    def frame_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of frame ``name`` in the world at the last update."""
        self._sync()
        oMf = self.pin_data.oMf[self.frame_id(name)]
        return oMf.rotation.copy(), oMf.translation.copy()

    def frame_jacobian(self, name: str) -> np.ndarray:
        """∂p/∂q (3 × nq) of frame ``name``'s origin, world-aligned."""
        self._sync()
        J = pin.getFrameJacobian(self.pin_model, self.pin_data, self.frame_id(name), _LWA)
        return J[:3, self._iv]

    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_wc, p_wc): world ← optical frame of camera ``name``."""
        self._sync()
        oMf = self.pin_data.oMf[self._cam_fid[name]]
        return oMf.rotation.copy(), oMf.translation.copy()

    @property
    def frame_names(self) -> list[str]:
        """Every frame of the model (links, joints, cameras, virtual tips)."""
        return [f.name for f in self.pin_model.frames]

    def frame_pose_at(self, name: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_wf, p_wf): world ← frame ``name`` at q (head joints, optionally followed by the
        virtual lengths), computed aside: the cached kinematics of :meth:`update` stay as
        they are.

        Raises:
            KeyError: no frame ``name``.
        """
        if not self.pin_model.existFrame(name):
            raise KeyError(name)
        q = np.asarray(q, float)
        full = self.rest.copy()
        full[: q.size] = q
        q_pin = self._q_pin.copy()
        q_pin[self._iq] = full
        data = self.pin_model.createData()
        pin.framesForwardKinematics(self.pin_model, data, q_pin)
        oMf = data.oMf[self.pin_model.getFrameId(name)]
        return oMf.rotation.copy(), oMf.translation.copy()

    def project(self, name: str, point_w: np.ndarray, inside_only: bool = True) -> np.ndarray:
        """Pixel (u, v) of a world point in camera ``name``; NaN behind or (optionally) outside."""
        R, p = self.camera_pose(name)
        return project(self.cameras[name], R, p, point_w, inside_only)

    def clamp(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """Uniform q inside the limits, shrunk by ``margin`` (fraction of each range)."""
        span = self.upper - self.lower
        return rng.uniform(self.lower + margin * span, self.upper - margin * span)
