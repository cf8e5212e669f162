"""The calibration file: what ``qp-gaze calibrate`` writes and ``HeadModel`` applies.

A calibration produces *corrections* of the nominal model, never a second model:

``cameras``
    each camera's intrinsics [px] (qp_gaze's continuous pixels: OpenCV's + 0.5), replacing
    the robot file's;
``joint_zero_offsets_rad``
    per controlled joint, δ [rad, or m for a prismatic joint] with *true angle = reading + δ*;
    applied as the joint's placement rotated about its own axis by δ (translated along it for a
    prismatic joint), so that M(q_reading) = M_true(q_reading + δ) while the limits stay in the
    encoder's coordinates, where the servos enforce them;
``joint_origin_corrections``
    per URDF joint (movable or fixed — a camera's fixed joint is its mount), a translation
    [m] added to the origin (parent frame) and a rotation vector [rad] turning the origin's
    frame (``R ← R·Exp(rotation)``).

HeadModel rewrites the URDF's ``<origin>`` elements with these before pinocchio (and placo,
and the compiled kinematics, all of which read the same text) load it. The virtual link of each
eye then runs along the narrow camera's ray through the *image centre* (W/2, H/2) — with a
calibrated principal point off the centre, the optical axis would put the target at the
principal point, and what qp_gaze (and the paper) measures is the distance from the centre.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from qp_gaze.calibration.geometry import exp_so3, matrix_to_rpy, rpy_to_matrix
from qp_gaze.camera import PinholeCamera
from qp_gaze.config import CameraIntrinsics
from qp_gaze.errors import ConfigError

FORMAT = "qp_gaze.calibration/1"
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
# corrections beyond these are not calibration but a different robot (a typo, a wrong file)
MAX_ZERO = 0.5  # [rad or m]
MAX_TRANSLATION_M = 0.05
MAX_ROTATION_RAD = 0.5


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class OriginCorrection(_Strict):
    translation_m: Vec3
    rotation_rad: Vec3


class CalibrationFile(_Strict):
    """The schema of ``calibration.yaml``."""

    format: str
    robot: str
    cameras: dict[str, CameraIntrinsics]
    joint_zero_offsets_rad: dict[str, Finite]
    joint_origin_corrections: dict[str, OriginCorrection]


class Calibration:
    """A validated calibration (see the module docstring); ``source`` names its file."""

    def __init__(self, data: CalibrationFile, source: str = "calibration") -> None:
        self.data = data
        self.source = source
        self.robot = data.robot
        self.cameras = {k: PinholeCamera.from_config(v) for k, v in data.cameras.items()}
        self.zero = dict(data.joint_zero_offsets_rad)
        self.origin = {k: (np.array(v.translation_m), np.array(v.rotation_rad))
                       for k, v in data.joint_origin_corrections.items()}
        for name, z in self.zero.items():
            if abs(z) > MAX_ZERO:
                raise ConfigError(source, f"joint_zero_offsets_rad.{name}", f"{z} is not a "
                                  f"calibration correction (|δ| ≤ {MAX_ZERO})")
        for name, (t, w) in self.origin.items():
            if np.linalg.norm(t) > MAX_TRANSLATION_M or np.linalg.norm(w) > MAX_ROTATION_RAD:
                raise ConfigError(source, f"joint_origin_corrections.{name}", "too large for "
                                  f"a calibration correction (translation ≤ "
                                  f"{MAX_TRANSLATION_M} m, rotation ≤ {MAX_ROTATION_RAD} rad)")

    # ------------------------------------------------------------------ file

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read and validate ``path``.

        Raises:
            ConfigError: naming the file and the key.
        """
        path = Path(path)
        src = str(path)
        if not path.is_file():
            raise ConfigError(src, "", "calibration file does not exist" if not path.exists()
                              else "is not a file; give the calibration.yaml of "
                              "qp-gaze calibrate")
        try:
            raw = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ConfigError(src, "", f"is not a readable YAML file: "
                              f"{str(exc).splitlines()[0]}") from None
        if not isinstance(raw, dict):
            raise ConfigError(src, "", "must be a mapping (a calibration.yaml written by "
                              "qp-gaze calibrate)")
        if raw.get("format") != FORMAT:
            raise ConfigError(src, "format", f"expected {FORMAT!r}, got {raw.get('format')!r}")
        try:
            data = CalibrationFile.model_validate(raw)
        except ValidationError as exc:
            err = exc.errors()[0]
            key = ".".join(str(p) for p in err["loc"])
            if err["type"] == "extra_forbidden":
                msg = "unknown key"
                if "." not in key:
                    msg += f"; allowed: {', '.join(CalibrationFile.model_fields)}"
            elif err["type"] == "missing":
                msg = "missing"
            else:
                msg = err["msg"]
                if "input" in err and not isinstance(err["input"], (dict, list)):
                    msg += f" (got {err['input']!r})"
            raise ConfigError(src, key, msg) from None
        return cls(data, src)

    def dump(self) -> dict[str, Any]:
        return self.data.model_dump(mode="json")

    def write(self, path: Path, header: str = "") -> None:
        """Write to ``path`` (a temporary name, then renamed: never half a file)."""
        text = header + yaml.safe_dump(self.dump(), sort_keys=False, width=100)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)

    @classmethod
    def from_parts(cls, robot: str, cameras: dict[str, PinholeCamera],
                   zero: dict[str, float], origin: dict[str, tuple[np.ndarray, np.ndarray]],
                   source: str = "calibration") -> Calibration:
        data = CalibrationFile(
            format=FORMAT, robot=robot,
            cameras={k: CameraIntrinsics(width=c.width, height=c.height, fx=c.fx, fy=c.fy,
                                         cx=c.cx, cy=c.cy) for k, c in cameras.items()},
            joint_zero_offsets_rad={k: float(v) for k, v in zero.items()},
            joint_origin_corrections={k: OriginCorrection(
                translation_m=tuple(float(x) for x in t),  # type: ignore[arg-type]
                rotation_rad=tuple(float(x) for x in w))  # type: ignore[arg-type]
                for k, (t, w) in origin.items()})
        return cls(data, source)

    # ------------------------------------------------------------------ applying

    def apply_to_urdf(self, urdf_text: str, controlled: list[str]) -> str:
        """The URDF with every correction written into its joints' ``<origin>``.

        Raises:
            ConfigError: the calibration names a joint the URDF lacks, a zero offset of a
                joint that is not controlled, or belongs to another robot.
        """
        root = ET.fromstring(urdf_text)
        name = root.get("name", "")
        if name != self.robot:
            raise ConfigError(self.source, "robot", f"calibration of {self.robot!r}, but the "
                              f"URDF is {name!r}")
        joints = {j.get("name"): j for j in root.iter("joint")}
        for jn in self.zero:
            if jn not in controlled:
                raise ConfigError(self.source, f"joint_zero_offsets_rad.{jn}", "not a "
                                  f"controlled joint (controlled: {', '.join(controlled)})")
        for jn in [*self.zero, *self.origin]:
            if jn not in joints:
                key = ("joint_zero_offsets_rad" if jn in self.zero
                       else "joint_origin_corrections")
                raise ConfigError(self.source, f"{key}.{jn}", "no such joint in the URDF")
        for jn in sorted(set(self.zero) | set(self.origin)):
            j = joints[jn]
            origin = j.find("origin")
            if origin is None:
                origin = ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
            xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
            R = rpy_to_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()]))
            if jn in self.origin:
                t, w = self.origin[jn]
                xyz = xyz + t
                R = R @ exp_so3(w)
            delta = self.zero.get(jn, 0.0)
            if delta:
                ax = j.find("axis")
                axis = np.array([float(v) for v in (ax.get("xyz", "1 0 0") if ax is not None
                                                    else "1 0 0").split()])
                axis /= np.linalg.norm(axis)
                if j.get("type") == "prismatic":
                    xyz = xyz + R @ axis * delta
                else:
                    R = R @ exp_so3(axis * delta)
            origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
            origin.set("rpy", " ".join(repr(float(v)) for v in matrix_to_rpy(R)))
        return ET.tostring(root, encoding="unicode")

    def apply_to_cameras(self, cameras: dict[str, PinholeCamera]) -> dict[str, PinholeCamera]:
        """The robot file's intrinsics with the calibrated ones in place.

        Raises:
            ConfigError: a camera the robot lacks, or another image size.
        """
        out = dict(cameras)
        for name, cam in self.cameras.items():
            if name not in cameras:
                raise ConfigError(self.source, f"cameras.{name}", f"no such camera (the "
                                  f"robot's: {', '.join(cameras)})")
            old = cameras[name]
            if (old.width, old.height) != (cam.width, cam.height):
                raise ConfigError(self.source, f"cameras.{name}", f"{cam.width} × "
                                  f"{cam.height} px, the robot's camera is {old.width} × "
                                  f"{old.height}")
            out[name] = cam
        return out


def centre_ray(cam: PinholeCamera) -> tuple[float, float, float]:
    """Unit direction (optical frame) of the ray through the image centre (W/2, H/2)."""
    a = (cam.width / 2 - cam.cx) / cam.fx
    b = (cam.height / 2 - cam.cy) / cam.fy
    n = math.sqrt(a * a + b * b + 1.0)
    return (a / n, b / n, 1.0 / n)


def _chain(root: ET.Element, link: str) -> list[ET.Element]:
    """The joints from the URDF's root to ``link``, root first."""
    by_child = {j.find("child").get("link"): j for j in root.iter("joint")  # type: ignore
                if j.find("child") is not None}
    out = []
    while link in by_child:
        j = by_child[link]
        out.append(j)
        link = j.find("parent").get("link")  # type: ignore[union-attr]
    return out[::-1]


def _origin(j: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = j.find("origin")
    xyz = np.array([float(v) for v in (o.get("xyz", "0 0 0") if o is not None
                                        else "0 0 0").split()])
    rpy = np.array([float(v) for v in (o.get("rpy", "0 0 0") if o is not None
                                        else "0 0 0").split()])
    return rpy_to_matrix(rpy), xyz


def _axis(j: ET.Element) -> np.ndarray:
    a = j.find("axis")
    v = np.array([float(x) for x in (a.get("xyz", "1 0 0") if a is not None
                                      else "1 0 0").split()])
    return v / np.linalg.norm(v)


def pan_axes(urdf_text: str, eyes: list[tuple[str, str]], tolerance_rad: float = 0.01
              ) -> list[np.ndarray] | None:
    """Each eye's pan axis in its narrow camera's optical frame (at zero), for two eyes that
    aim with parallel joints (independent pans under a common tilt, axes within
    ``tolerance_rad``); None for any other head."""
    if len(eyes) != 2:
        return None
    root = ET.fromstring(urdf_text)
    chains = [_chain(root, cam) for _, cam in eyes]
    names = [[j.get("name") for j in c] for c in chains]
    axes_cam, axes_common = [], []
    for k, chain in enumerate(chains):
        own = [j for j in chain if j.get("name") not in names[1 - k]]
        movable = [j for j in own if j.get("type") in ("revolute", "continuous")]
        if not movable:
            return None
        pan = movable[-1]
        i = chain.index(pan)
        # pan frame → camera: the origins after the pan joint (at zero)
        R = np.eye(3)
        for j in chain[i + 1:]:
            R = R @ _origin(j)[0]
        axes_cam.append(R.T @ _axis(pan))
        # common frame → pan frame: the own origins down to the pan joint
        Rc = np.eye(3)
        for j in own[:own.index(pan) + 1]:
            Rc = Rc @ _origin(j)[0]
        axes_common.append(Rc @ _axis(pan))
    if np.arccos(np.clip(axes_common[0] @ axes_common[1], -1.0, 1.0)) > tolerance_rad:
        return None
    return axes_cam


def _elevations(rays: dict[str, np.ndarray], eyes: list[tuple[str, str]],
                axes: list[np.ndarray]) -> list[float]:
    """Each eye's centre-ray elevation [rad] over the plane normal to its pan axis."""
    return [float(np.arcsin(np.clip(rays[e] @ a, -1.0, 1.0)))
            for (e, _), a in zip(eyes, axes, strict=True)]


def vertical_disparity_rad(urdf_text: str, eyes: list[tuple[str, str]],
                           cameras: dict[str, PinholeCamera]) -> float | None:
    """The eyes' vertical disparity [rad]: the difference of their narrow centre rays'
    angles to the pan axes — what no pan can change and a common tilt can only share, so a
    far target stays ``f_y·tan(|Δ|/2)`` [px] off the centre of each narrow image, however
    well the head is calibrated. None for heads without two parallel-pan eyes."""
    axes = pan_axes(urdf_text, eyes)
    if axes is None:
        return None
    rays = {eye: np.array(centre_ray(cameras[cam])) for eye, cam in eyes}
    elev = _elevations(rays, eyes, axes)
    return elev[1] - elev[0]


def virtual_axes(urdf_text: str, eyes: list[tuple[str, str]],
                 cameras: dict[str, PinholeCamera], tolerance_rad: float = 0.01
                 ) -> dict[str, tuple[float, float, float]]:
    """Each eye's virtual-link direction (its narrow camera's optical frame) for a calibrated
    head: the ray through the image centre — and, for two eyes that aim with parallel joints
    (independent pans under a common tilt), those rays turned towards each other until they
    make the same angle with the pan axes.

    Why: two eyes whose centre rays make different angles with the pan axes (a vertical
    disparity, e.g. 1° from the camera mounts, :func:`vertical_disparity_rad`) can never both
    pass through one point: only the pans change the eyes' relative pose, and the pans cannot
    change the angle of a ray to their axis. The virtual mechanism would then ask for the
    impossible, and the QP's least-squares compromise drifts along the joints (measured: neck
    pitch and eye tilt into their limits, 200 px off at 1 m). Sharing the disparity between
    the eyes instead keeps the task feasible and puts each eye off by half of it — the least
    worst error there is.
    """
    rays = {eye: np.array(centre_ray(cameras[cam])) for eye, cam in eyes}
    axes = pan_axes(urdf_text, eyes, tolerance_rad)
    if axes is None:
        return {k: tuple(float(x) for x in v) for k, v in rays.items()}  # type: ignore
    elev = _elevations(rays, eyes, axes)
    target = 0.5 * (elev[0] + elev[1])
    out = {}
    for (e, _), a in zip(eyes, axes, strict=True):
        ray = rays[e]
        horizontal = ray - (ray @ a) * a
        horizontal /= np.linalg.norm(horizontal)
        v = np.cos(target) * horizontal + np.sin(target) * a
        out[e] = tuple(float(x) for x in v / np.linalg.norm(v))
    return out
