"""YAML task files → typed, validated settings.

A task file is a mapping with the sections ``robot``, ``limits``, ``controller``, ``tasks``,
``scenario``, ``perception``, ``model_errors``, ``base_motion``, ``imu``, ``sim``, ``run``,
``saccades`` and ``events``. Experiment files start with ``base: default.yaml`` and give only
what differs: mappings are merged key by key, everything else replaces. The defaults live in one
place, ``tasks/default.yaml``; the schema below has no defaults for tunables, so a complete file
is the only source of every weight, gain, limit, rate and solver setting.

``robot`` may be a path to a robot file (relative to the file naming it) or an inline mapping.
Paths inside a robot section are relative to the file they are written in. Any path (``base``,
``robot``, ``urdf``, ``mjcf``) written ``qp_gaze:<path>`` names a file shipped with qp_gaze
(:mod:`qp_gaze.resources`): ``base: qp_gaze:tasks/default.yaml`` in a file of your own.

Every key maps one-to-one onto a constructor keyword (``tasks.gaze`` → ``GazeTask(**…)``).
The ``tasks`` section is open (:class:`TasksConfig`): each entry names its kind, and is checked
by that kind's settings class, which lives next to the task in ``qp_gaze/tasks/``.
Validation errors name the file, the dotted key path and what is allowed (:class:`ConfigError`).
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from qp_gaze import resources
from qp_gaze.errors import ConfigError

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
# Bounds that catch absurd values (a typo of 1e9), far outside anything useful.
Weight = Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)]
PosWeight = Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]
Gain = Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)]  # [1/s]
Unit = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
Hue = Annotated[float, Field(ge=0, le=360, allow_inf_nan=False)]  # [deg]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False, frozen=False)


# --------------------------------------------------------------------------- robot


class CameraIntrinsics(_Strict):
    """Pinhole intrinsics [px]; (cx, cy) in continuous pixel coordinates."""

    width: Annotated[int, Field(gt=0, le=16384)]
    height: Annotated[int, Field(gt=0, le=16384)]
    fx: PosFloat
    fy: PosFloat
    cx: Finite
    cy: Finite


class EyeConfig(_Strict):
    """One eye: its foveal (narrow) camera frame, which carries the virtual link, and
    optionally a wide-angle camera frame used for perception."""

    name: Annotated[str, Field(min_length=1)]
    narrow: Annotated[str, Field(min_length=1)]
    wide: str | None = None


class RobotConfig(_Strict):
    """The ``robot:`` section: any URDF head, its controlled joints and its eyes."""

    urdf: Path
    mjcf: Path | None = None
    joints: Annotated[list[str], Field(min_length=1)]
    locked: dict[str, Finite] = Field(default_factory=dict)
    eyes: list[EyeConfig]
    optical_axis: Vec3
    virtual_length_m: tuple[PosFloat, PosFloat]
    virtual_speed_m_s: PosFloat
    cameras: dict[str, CameraIntrinsics]
    rest: dict[str, Finite] = Field(default_factory=dict)
    # the joints that turn the cameras in the head (the eyes'), the rest of ``joints`` being
    # the neck: eye–head coordination, saccades' speed limits, the demo's "eyes only" preset
    eye_joints: list[str] = Field(default_factory=list)
    # what each joint's servo can do (robots/generate.py writes them from the MJCF): the
    # deceleration its effort limit gives at its largest inertia [rad/s² or m/s²], and its
    # response lag (kv + damping)/kp [s]; they bound q̇ by the braking distance to each limit
    # (qp_gaze.kernels.safety). A joint not listed has no braking bound. The deflection [rad
    # or m]: how far the others' accelerations can push its servo holding still — it stops at
    # least that far inside its limits (raising limits.stop_margin_rad for it; unlisted: 0).
    deceleration_rad_s2: dict[str, PosFloat] = Field(default_factory=dict)
    servo_lag_s: dict[str, NonNegFloat] = Field(default_factory=dict)
    servo_deflection_rad: dict[str, NonNegFloat] = Field(default_factory=dict)

    @field_validator("eyes")
    @classmethod
    def _one_or_two_eyes(cls, eyes: list[EyeConfig]) -> list[EyeConfig]:
        if not 1 <= len(eyes) <= 2:
            raise ValueError(f"give one or two eyes, got {len(eyes)}")
        names = [e.name for e in eyes]
        if len(set(names)) != len(names):
            raise ValueError(f"eye names must differ, got {names}")
        return eyes

    @field_validator("joints")
    @classmethod
    def _unique_joints(cls, joints: list[str]) -> list[str]:
        dup = sorted({j for j in joints if joints.count(j) > 1})
        if dup:
            raise ValueError(f"joints listed twice: {dup}")
        return joints

    @field_validator("optical_axis")
    @classmethod
    def _unit_axis(cls, axis: Vec3) -> Vec3:
        n = math.sqrt(sum(a * a for a in axis))
        if n < 1e-9:
            raise ValueError("optical_axis must be a non-zero 3-vector")
        return tuple(a / n for a in axis)  # type: ignore[return-value]

    @field_validator("virtual_length_m")
    @classmethod
    def _range(cls, r: tuple[float, float]) -> tuple[float, float]:
        if r[0] >= r[1]:
            raise ValueError(f"min must be below max, got {list(r)}")
        return r

    @model_validator(mode="after")
    def _cameras_known(self) -> RobotConfig:
        for i, eye in enumerate(self.eyes):
            for role in ("narrow", "wide"):
                frame = getattr(eye, role)
                if frame is not None and frame not in self.cameras:
                    raise ValueError(
                        f"eyes.{i}.{role}: camera {frame!r} has no intrinsics under cameras "
                        f"(cameras given: {sorted(self.cameras)})"
                    )
        both = set(self.joints) & set(self.locked)
        if both:
            raise ValueError(f"joints both controlled and locked: {sorted(both)}")
        return self


class LimitsConfig(_Strict):
    """Narrower limits than the URDF's, for experiments (e.g. head-tilt limit 0.2 rad)."""

    position_rad: dict[str, tuple[Finite, Finite]]
    velocity_rad_s: dict[str, PosFloat]
    deceleration_rad_s2: dict[str, PosFloat]  # lower than the robot's (braking bound)
    stop_margin_rad: Annotated[float, Field(ge=0, le=0.1, allow_inf_nan=False)]  # every head
    # joint brakes to stop at least this far inside its limits (room for what the others'
    # motion pushes a joint standing at its limit; the robot's servo_deflection_rad where larger)


# --------------------------------------------------------------------------- controller


MAX_ITER_CAP = 10_000  # the largest iteration cap a solver may be given (see QpSettings)


class QpSettings(_Strict):
    solver: Literal["osqp", "daqp", "proxsuite", "boxqp"]
    priority: Literal["soft", "strict"]
    damping: Annotated[float, Field(ge=0, le=1e3, allow_inf_nan=False)]
    eps_abs: Annotated[float, Field(gt=0, le=1e-2, allow_inf_nan=False)]
    eps_rel: Annotated[float, Field(ge=0, le=1e-2, allow_inf_nan=False)]
    # Iteration caps (no solve may block the loop; a capped solve is a counted fallback). The
    # upper bounds keep a capped tick under ~20 ms at the costs measured here (strict priority's
    # OSQP ≈ 0.4–1.8 µs per iteration with the machine's load, proxsuite ≈ 1.7 µs per inner
    # iteration): a larger cap is no cap. The defaults (tasks/default.yaml) keep one tick under
    # 5 ms (qp-gaze bench prints the worst strict tick).
    max_iter: Annotated[int, Field(ge=1, le=MAX_ITER_CAP)]
    polishing: bool
    scaling: Annotated[int, Field(ge=0, le=100)]
    proxsuite_max_iter: Annotated[int, Field(ge=1, le=MAX_ITER_CAP)]
    proxsuite_max_iter_in: Annotated[int, Field(ge=1, le=MAX_ITER_CAP)]

    @model_validator(mode="after")
    def _proxsuite_cap(self) -> QpSettings:
        worst = self.proxsuite_max_iter * self.proxsuite_max_iter_in
        if worst > MAX_ITER_CAP:
            raise ValueError(f"proxsuite_max_iter × proxsuite_max_iter_in = {worst} inner "
                             f"iterations per solve is no cap; allowed: ≤ {MAX_ITER_CAP}")
        return self

    @model_validator(mode="after")
    def _boxqp(self) -> QpSettings:
        if self.solver == "boxqp" and self.priority != "soft":
            raise ValueError("solver boxqp solves bound-constrained QPs only; strict priority "
                             "needs general constraints: use osqp, daqp or proxsuite")
        if self.solver == "boxqp" and self.damping <= 0:
            raise ValueError("solver boxqp needs damping > 0 (its Hessian must be positive "
                             "definite)")
        return self


class PinvSettings(_Strict):
    damping: Annotated[float, Field(ge=0, le=1e3, allow_inf_nan=False)]
    singular_threshold: NonNegFloat
    scale_to_velocity_limits: bool


class ControllerConfig(_Strict):
    mode: Literal["qp", "pinv", "placo"]
    rate_hz: Annotated[float, Field(gt=0, le=10000)]
    joint_weights: dict[str, PosWeight]
    qp: QpSettings
    pinv: PinvSettings


# --------------------------------------------------------------------------- tasks


class TasksConfig(BaseModel):
    """The ``tasks:`` section: ``<name>: {kind: <kind>, <setting>: …}`` per task, in the order
    their terms are summed. ``kind`` (a registered task kind, see :mod:`qp_gaze.tasks`)
    defaults to the name, so ``tasks.gaze.kp`` is the gaze task's gain; an entry named after a
    kind must be of that kind. Each entry is validated by its kind's settings class; a new
    instance of a kind (``posture_eyes: {kind: posture, joints: […]}``) starts from that kind's
    entry in the base chain's complete file (tasks/default.yaml) — see :func:`load_config`.
    Exactly one task is the primary (kind ``gaze``).

    ``cfg.tasks.<name>`` is the entry's validated settings; :meth:`entries` gives (kind,
    settings) by name.
    """

    model_config = ConfigDict(extra="allow", frozen=False)
    _kinds: dict[str, str] = PrivateAttr(default_factory=dict)

    @model_validator(mode="wrap")
    @classmethod
    def _entries(cls, data: Any, handler: Any) -> TasksConfig:
        if isinstance(data, TasksConfig):
            return data
        if not isinstance(data, dict):
            return handler(data)  # pydantic's own "valid dictionary" error
        from qp_gaze.tasks import TASK_KINDS  # the tasks import this module: import late

        fields: dict[str, Any] = {}
        values: dict[str, Any] = {}
        kinds: dict[str, str] = {}
        for name, entry in data.items():
            if not isinstance(entry, dict):
                fields[name] = (dict, ...)
                values[name] = entry
                continue
            kind = entry.get("kind", name)
            problem = _kind_problem(str(name), kind, TASK_KINDS)
            if problem:
                fields[name] = (Annotated[Any, AfterValidator(_fail(problem))], ...)
                values[name] = entry
                continue
            kinds[name] = kind
            fields[name] = (TASK_KINDS[kind].Settings, ...)
            values[name] = {k: v for k, v in entry.items() if k != "kind"}
        section = create_model("tasks", __config__=ConfigDict(extra="forbid"), **fields)
        checked = section.model_validate(values)
        primary = [n for n, k in kinds.items() if TASK_KINDS[k].primary]
        if len(primary) != 1:
            raise ValueError(f"tasks: needs exactly one gaze task (the primary), got "
                             f"{primary or 'none'}; e.g. gaze: {{weight: 1.0, kp: 10.0}}")
        out = handler({n: getattr(checked, n) for n in values})
        out._kinds = kinds
        return out

    def entries(self) -> dict[str, tuple[str, BaseModel]]:
        """name → (kind, validated settings), in the section's order."""
        extra = self.__pydantic_extra__ or {}
        return {n: (self._kinds[n], extra[n]) for n in extra}

    def kind_of(self, name: str) -> str:
        return self._kinds[name]


def _kind_problem(name: str, kind: Any, kinds: dict[str, Any]) -> str:
    """Why ``kind`` cannot be the kind of entry ``name`` ('' if it can)."""
    known = ", ".join(sorted(kinds))
    if not isinstance(kind, str):
        return f"kind must be the name of a task kind ({known}), got {kind!r}"
    if kind not in kinds:
        if kind == name:
            return (f"unknown task {name!r}: name a task kind ({known}) or give its kind, "
                    f"e.g. {name}: {{kind: posture, …}}")
        return f"unknown task kind {kind!r}; known kinds: {known}"
    if name in kinds and kind != name:
        return (f"an entry named after the kind {name!r} must be of that kind (got kind "
                f"{kind!r}); give this task another name")
    return ""


def _fail(message: str):
    def check(value: Any) -> Any:
        raise ValueError(message)

    return check


# --------------------------------------------------------------------------- scenario / sim / run


Pixel = tuple[Finite, Finite]


class PixelTarget(_Strict):
    """A pixel (u, v) [px] of one camera, and the depth of the point along that camera's optical
    axis (its z in the optical frame) [m]; ``depth_m: null`` takes the depth at which the eyes
    converge now (the fixation point's)."""

    camera: Annotated[str, Field(min_length=1)]
    uv_px: Pixel
    depth_m: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)] | None


class StereoPixels(_Strict):
    """The same point's pixel [px] in the left and in the right wide camera (triangulated)."""

    left_px: Pixel
    right_px: Pixel


_ACTIONS = ("look_at_point_m", "look_at_pixel", "look_at_stereo_pixels", "track", "stabilise",
            "block", "release")


class GazeCommand(_Strict):
    """One timed command of ``scenario.commands`` (at ``t_s``), exactly one action:
    ``look_at_point_m`` (a world point), ``look_at_pixel``, ``look_at_stereo_pixels`` (each
    turned into a world point when the command runs, with the head's pose then), ``track: true``
    (follow the perceived target again), ``stabilise: true`` (hold the point fixated now from
    the IMU alone, :mod:`qp_gaze.perception.stabiliser`), ``block`` / ``release`` (joints, or
    ``eyes`` / ``neck`` for the robot's ``eye_joints`` / the others; ``release: [all]``)."""

    t_s: NonNegFloat
    look_at_point_m: Vec3 | None = None
    look_at_pixel: PixelTarget | None = None
    look_at_stereo_pixels: StereoPixels | None = None
    track: Literal[True] | None = None
    stabilise: Literal[True] | None = None
    block: list[str] | None = None
    release: list[str] | None = None

    @model_validator(mode="after")
    def _one_action(self) -> GazeCommand:
        given = [a for a in _ACTIONS if getattr(self, a) is not None]
        if len(given) != 1:
            raise ValueError(f"a command needs exactly one of {', '.join(_ACTIONS)} (besides "
                             f"t_s), got {given or 'none'}")
        return self

    @property
    def action(self) -> str:
        return next(a for a in _ACTIONS if getattr(self, a) is not None)


class ScenarioConfig(_Strict):
    """Target motion in the world frame [m].

    ``static``: at ``position_m``. ``sinusoid``: ``position_m + amplitude_m·sin(2π·f·t)``.
    ``waypoints``: piecewise linear through ``points_m`` at ``times_s``, holding the last.
    ``steps``: each of ``points_m`` held for ``dwell_s``. ``commands``: timed gaze commands
    (:class:`GazeCommand`), in time order.
    """

    kind: Literal["static", "sinusoid", "waypoints", "steps"]
    position_m: Vec3
    amplitude_m: Vec3
    frequency_hz: NonNegFloat
    points_m: list[Vec3]
    times_s: list[NonNegFloat]
    dwell_s: PosFloat
    occlusion_s: list[NonNegFloat]  # [] or [start, end]: an occluder hides the target (MuJoCo)
    commands: list[GazeCommand]

    @model_validator(mode="after")
    def _points(self) -> ScenarioConfig:
        times = [c.t_s for c in self.commands]
        if any(b < a for a, b in itertools.pairwise(times)):
            raise ValueError(f"commands must be in time order (t_s), got {times}")
        if self.kind in ("waypoints", "steps") and not self.points_m:
            raise ValueError(f"kind {self.kind!r} needs at least one entry in points_m")
        if self.occlusion_s and (len(self.occlusion_s) != 2
                                 or self.occlusion_s[1] <= self.occlusion_s[0]):
            raise ValueError(f"occlusion_s must be [] or [start, end] with end > start, got "
                             f"{self.occlusion_s}")
        if self.kind == "waypoints":
            if len(self.times_s) != len(self.points_m):
                raise ValueError("waypoints need one time in times_s per point in points_m")
            if any(b <= a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
                raise ValueError("times_s must increase strictly")
        return self


class FilterConfig(_Strict):
    """Constant-velocity Kalman filter on the triangulated target (state r, ṙ)."""

    accel_sigma_m_s2: PosFloat  # process noise: white acceleration σ [m/s²]
    meas_sigma_m: PosFloat  # floor of a triangulated point's noise σ per axis [m]
    # σ [px] of a wide-camera pixel in the measurement model: the stereo covariance (depth σ
    # ∝ depth²·σ/(f·baseline), along the viewing ray) and the depth's confidence follow from it
    pixel_sigma_px: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)]


class PerceptionConfig(_Strict):
    """How the controller learns r and ṙ.

    ``truth``: the scenario's exact r, ṙ (no vision). ``projected``: the true target projected
    into the simulated wide cameras + Gaussian pixel noise, then the same triangulation and
    filter as ``rendered``, which renders both wide cameras, segments the target by colour and
    triangulates with the *controller's* model of the camera poses.
    """

    mode: Literal["truth", "projected", "rendered"]
    rate_hz: Annotated[float, Field(gt=0, le=1000)]
    pixel_noise_px: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]
    hsv_low: tuple[Hue, Unit, Unit]  # H [deg 0–360], S, V [0–1]
    hsv_high: tuple[Hue, Unit, Unit]
    min_blob_px: Annotated[int, Field(ge=1)]
    filter: FilterConfig
    jump_deg: Annotated[float, Field(gt=0, le=180, allow_inf_nan=False)]  # a frame this far
    # from the filter's prediction (seen from the eyes) restarts the filter: a target jump
    hold_s: NonNegFloat  # after losing the target: hold the last estimate this long,
    predict_s: NonNegFloat  # then extrapolate with the filter's ṙ this long, then rest
    foveal: bool  # also find the target in the narrow images; once both see it, triangulate
    # with the narrow pair (not in the paper: qp_gaze.perception.pipeline)
    foveal_max_depth_m: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]  # … while
    # the narrow rays meet ahead within this depth [m]; beyond, the wide pair


class SaccadesConfig(_Strict):
    """Saccades (:mod:`qp_gaze.behaviour.saccades`): when the target is more than
    ``activation_deg`` away from where the eyes look (seen from each eye), and no saccade ended
    in the last ``inhibition_s``, the gaze reference moves there on a minimum-jerk path of
    duration T = max(duration_base_s + duration_per_deg_s·A, 1.875·A / (speed_fraction·v)),
    A the amplitude, v the slowest eye joint's speed limit: the human main sequence, slowed
    where it would ask the eyes for more than ``speed_fraction`` of their limit."""

    enabled: bool
    activation_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)]
    inhibition_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]
    duration_base_s: Annotated[float, Field(gt=0, le=2, allow_inf_nan=False)]
    duration_per_deg_s: Annotated[float, Field(ge=0, le=0.1, allow_inf_nan=False)]
    speed_fraction: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]


class EventsConfig(_Strict):
    """Thresholds of the motion events (:mod:`qp_gaze.behaviour.events`). The gaze error is the
    angle [deg] between an eye's optical axis and its line to the target estimate (the largest
    of the eyes). Motion onset: the error exceeds ``onset_deg`` or a joint moves faster than
    ``onset_speed_rad_s``; motion done: error ≤ ``done_deg`` and every joint slower than
    ``done_speed_rad_s`` for ``done_hold_s``. A joint closer than ``limit_margin_rad`` to a
    limit has reached it (again once it has left by twice that)."""

    onset_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)]
    onset_speed_rad_s: PosFloat
    done_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)]
    done_speed_rad_s: PosFloat
    done_hold_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]
    limit_margin_rad: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class ModelErrorsConfig(_Strict):
    """Perturb the *simulated* head relative to the controller's nominal model (MuJoCo only):
    every link offset by up to ± link_offset_mm per axis, every joint zero by up to
    ± joint_offset_deg, every camera mounting by up to ± camera_mount_deg per axis, every
    camera's focal length by up to ± focal_pct per cent and its principal point by up to
    ± principal_px per image axis."""

    link_offset_mm: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]
    joint_offset_deg: Annotated[float, Field(ge=0, le=45, allow_inf_nan=False)]
    camera_mount_deg: Annotated[float, Field(ge=0, le=45, allow_inf_nan=False)]
    focal_pct: Annotated[float, Field(ge=0, le=50, allow_inf_nan=False)]
    principal_px: Annotated[float, Field(ge=0, le=200, allow_inf_nan=False)]
    seed: Annotated[int, Field(ge=0)]


class BaseAxisConfig(_Strict):
    """One sinusoid A·sin(2π·f·t + φ) of a base coordinate [m or rad]."""

    amplitude: Annotated[float, Field(ge=-2, le=2, allow_inf_nan=False)]
    frequency_hz: Annotated[float, Field(ge=0, le=20, allow_inf_nan=False)]
    phase_rad: Finite


class WalkingConfig(_Strict):
    """The walking preset (see :mod:`qp_gaze.sim.base_motion`): amplitudes at step rate."""

    step_hz: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)]
    sway_m: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)]
    bob_m: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)]
    yaw_rad: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
    roll_rad: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class BaseMotionConfig(_Strict):
    """The head's base: ``fixed`` (welded to the world), ``sinusoids`` (per axis) or
    ``walking`` (the preset). A moving base needs the MuJoCo sim."""

    kind: Literal["fixed", "sinusoids", "walking"]
    axes: dict[Literal["x", "y", "z", "yaw", "pitch", "roll"], BaseAxisConfig]
    walking: WalkingConfig
    compensate_acceleration: bool


class ImuConfig(_Strict):
    """The IMU on the head's base (MuJoCo gyro, accelerometer, orientation and the base's
    linear velocity): white noise σ per reading, a constant gyro bias, a latency (with
    ``compensate_latency`` the loop extrapolates the twist over it)."""

    gyro_noise_rad_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]
    gyro_bias_rad_s: Vec3
    accel_noise_m_s2: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]
    velocity_noise_m_s: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]
    latency_s: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)]
    compensate_latency: bool


class SimConfig(_Strict):
    kind: Literal["kinematic", "mujoco"]
    physics_hz: Annotated[float, Field(gt=0, le=100000)]
    initial: dict[str, Finite]


# --------------------------------------------------------------------------- ROS 2


# A ROS 2 name (topic or namespace): absolute, '/'-separated tokens of letters, digits and '_',
# no token starting with a digit, no '//' and no trailing '/'.
ROS_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")
DOMAIN_ID_MAX = 232  # Cyclone DDS: the largest id whose ports fit the RTPS port formula
Seconds = Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)]


class Ros2RobotConfig(_Strict):
    """``qp-gaze robot``: the MuJoCo head served as a ROS 2 robot (:class:`RobotServer`)."""

    joint_state_rate_hz: Annotated[float, Field(gt=0, le=10000, allow_inf_nan=False)]
    images: bool  # publish the wide cameras (Image + CameraInfo at perception.rate_hz)
    watchdog_s: Seconds  # no command this long → hold (set-point = measured, velocity 0)
    takeover_s: Seconds  # another writer's commands are refused until the owner is this silent


class Ros2ControllerConfig(_Strict):
    """``qp-gaze run --robot ros2``: the controller's side (:class:`Ros2Robot`)."""

    stale_s: Seconds  # newest joint state older than this (or not finite) → stop commanding
    robot_timeout_s: Seconds  # no valid joint state this long → exit non-zero
    connect_timeout_s: Seconds  # wait this long for the robot's first joint state
    target_timeout_s: Seconds  # a /gaze/target point is the target this long

    @model_validator(mode="after")
    def _timeouts(self) -> Ros2ControllerConfig:
        if self.robot_timeout_s < self.stale_s:
            raise ValueError(f"robot_timeout_s ({self.robot_timeout_s}) must be at least "
                             f"stale_s ({self.stale_s})")
        return self


class Ros2Config(_Strict):
    """DDS with ROS 2's conventions (topic names with the ``rt/`` prefix, ROS 2 type names).

    ``domain_id`` None takes ``$ROS_DOMAIN_ID`` (0 if unset), as ROS 2 does.
    """

    domain_id: Annotated[int, Field(ge=0, le=DOMAIN_ID_MAX)] | None
    namespace: str  # "" or an absolute ROS name prefixed to every topic, e.g. /head1
    command_topic: str
    status_rate_hz: Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]
    robot: Ros2RobotConfig
    controller: Ros2ControllerConfig

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, ns: str) -> str:
        if ns and not ROS_NAME.match(ns):
            raise ValueError(f"{ns!r} is not a ROS 2 namespace: give \"\" or an absolute name "
                             "such as /head1 (letters, digits, '_'; tokens separated by '/')")
        return ns

    @field_validator("command_topic")
    @classmethod
    def _topic(cls, name: str) -> str:
        if not ROS_NAME.match(name):
            raise ValueError(f"{name!r} is not an absolute ROS 2 topic name such as "
                             "/head_controller/joint_trajectory")
        return name


class RunConfig(_Strict):
    duration_s: Annotated[float, Field(gt=0, le=1e6)]
    settle_s: NonNegFloat
    seed: Annotated[int, Field(ge=0)]


class Config(_Strict):
    """A whole, validated task file."""

    robot: RobotConfig
    limits: LimitsConfig
    controller: ControllerConfig
    tasks: TasksConfig
    scenario: ScenarioConfig
    perception: PerceptionConfig
    model_errors: ModelErrorsConfig
    base_motion: BaseMotionConfig
    imu: ImuConfig
    sim: SimConfig
    run: RunConfig
    ros2: Ros2Config
    saccades: SaccadesConfig
    events: EventsConfig
    # A calibration.yaml of `qp-gaze calibrate` (relative to the file naming it): the
    # controller's and the perception's HeadModel apply its corrections; None: nominal model.
    calibration: Path | None = None
    source: Path | None = Field(default=None, exclude=True)
    # Where the robot section was written: its file, and whether inline in a task file (then
    # its keys are reported as robot.<key>).
    robot_source: str | None = Field(default=None, exclude=True)
    robot_inline: bool = Field(default=False, exclude=True)
    # For errors found after validation (build-time checks): the file that set each top-level
    # section, and the key paths a ``--set`` override gave.
    origins: dict[str, str] = Field(default_factory=dict, exclude=True)
    overridden: list[tuple[str, ...]] = Field(default_factory=list, exclude=True)

    def file_of(self, key: str) -> str:
        """Where the setting at the dotted ``key`` path (``limits.position_rad.head_pitch``)
        came from: ``"--set"`` if an override gave it (or a section above it), else the file
        that set its top-level section (a ``base:`` file, the robot file, the task file)."""
        parts = tuple(key.split("."))
        if any(parts[:len(k)] == k for k in self.overridden):
            return "--set"
        return origin_of({"": str(self.source), **self.origins}, key)

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` about the setting at ``key`` (a task-file key path), blamed
        on the file (or ``--set``) it came from."""
        return ConfigError(self.file_of(key), key, message)

    @field_validator("calibration", mode="before")
    @classmethod
    def _calibration_path(cls, value: Any) -> Any:
        if value is not None and not isinstance(value, (str, Path)):
            raise ValueError("must be the path of a calibration.yaml written by qp-gaze "
                             "calibrate (a string; null: no calibration)")
        return value

    @model_validator(mode="after")
    def _rates(self) -> Config:
        if self.sim.kind == "mujoco" and self.sim.physics_hz < self.controller.rate_hz:
            raise ValueError(
                f"sim.physics_hz ({self.sim.physics_hz}) must be at least "
                f"controller.rate_hz ({self.controller.rate_hz})"
            )
        if self.perception.rate_hz > self.controller.rate_hz:
            raise ValueError(
                f"perception.rate_hz ({self.perception.rate_hz}) must not exceed "
                f"controller.rate_hz ({self.controller.rate_hz}): frames are taken at ticks"
            )
        if self.sim.kind == "mujoco":
            k = self.sim.physics_hz / self.controller.rate_hz
            if abs(k - round(k)) > 1e-9 * k:
                raise ValueError(
                    f"sim.physics_hz ({self.sim.physics_hz}) must be a whole multiple of "
                    f"controller.rate_hz ({self.controller.rate_hz}): each control tick is a "
                    "whole number of physics steps")
        if self.run.settle_s > self.run.duration_s - 1.0 / self.controller.rate_hz:
            raise ValueError(
                f"run.settle_s ({self.run.settle_s}) must be below run.duration_s "
                f"({self.run.duration_s}) by at least one control tick"
            )
        return self


# --------------------------------------------------------------------------- loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last)."""

    def construct_mapping(self, node, deep=False):  # type: ignore[override]
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice in one mapping", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


@functools.lru_cache(maxsize=64)
def _parse_yaml(text: str) -> Any:
    """Parsed YAML, cached by content: a sweep loads the same files for every point, and the
    pure-Python parser is most of load_config's time (≈ 40 ms of 45). Callers copy it."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def _copy_tree(node: Any) -> Any:
    """A copy of parsed YAML (mappings, lists, scalars), ≈ 5× faster than copy.deepcopy."""
    if isinstance(node, dict):
        return {k: _copy_tree(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy_tree(v) for v in node]
    return node if isinstance(node, str | int | float | bool | type(None)) else copy.deepcopy(node)


def _read_yaml(path: Path, origin: str) -> dict[str, Any]:
    if not path.exists():
        raise ConfigError(str(path), origin, "file does not exist")
    if path.is_dir():
        raise ConfigError(str(path), origin, "is a directory; give a YAML file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(path), origin, f"cannot be read: {exc}") from exc
    try:
        data = _copy_tree(_parse_yaml(text))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(str(path), "", f"is not valid YAML{where}: {problem}") from exc
    if data is None:
        raise ConfigError(str(path), "", "is empty; a task file is a mapping of sections")
    if not isinstance(data, dict):
        raise ConfigError(str(path), "", f"must be a mapping, got {type(data).__name__}")
    return data


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _locate(value: str, here: Path, file: str, key: str) -> Path:
    """A path written in ``file`` under ``key``: ``qp_gaze:<path>`` names a file shipped with
    qp_gaze (:mod:`qp_gaze.resources`), anything else is relative to ``here``."""
    if not resources.is_bundled_ref(value):
        return (here / value).resolve()
    try:
        return resources.bundled(value).resolve()
    except ValueError as exc:
        raise ConfigError(file, key, str(exc)) from None


def _load_robot(value: Any, here: Path, file: str) -> tuple[Any, str]:
    """Resolve ``robot:`` to a mapping with absolute paths, and the file it came from."""
    if isinstance(value, str):
        path = _locate(value, here, file, "robot")
        data = _read_yaml(path, "robot")
        if "robot" in data and isinstance(data["robot"], dict) and len(data) == 1:
            data = data["robot"]
        return _absolute_paths(data, path.parent, str(path)), str(path)
    if isinstance(value, dict):
        return _absolute_paths(value, here, file), file
    return value, file


def _absolute_paths(robot: dict[str, Any], here: Path, file: str) -> dict[str, Any]:
    robot = dict(robot)
    for key in ("urdf", "mjcf"):
        if isinstance(robot.get(key), str):
            robot[key] = str(_locate(robot[key], here, file, key))
    return robot


def _key_paths(data: dict[str, Any], prefix: str = "") -> list[str]:
    """Every dotted key path of nested mappings (not into lists): {a: {b: 1}} → [a, a.b]."""
    out = []
    for key, value in data.items():
        path = f"{prefix}{key}"
        out.append(path)
        if isinstance(value, dict):
            out += _key_paths(value, path + ".")
    return out


def _without_robot(origins: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in origins.items() if k != "robot" and not k.startswith("robot.")}


def _resolve(path: Path, seen: tuple[Path, ...] = ()
             ) -> tuple[dict[str, Any], dict[str, str], Any]:
    """Read ``path`` with its ``base:`` chain; return the merged data, per dotted key path the
    file that last set it (for error messages; the robot section as a whole: its file), and
    the ``tasks`` section of the chain's complete file (the one without ``base:``,
    tasks/default.yaml): the kinds' defaults."""
    path = path.resolve()
    if path in seen:
        raise ConfigError(str(path), "base", "files include each other in a loop")
    data = _read_yaml(path, "")
    base_name = data.pop("base", None)
    origins = {key: str(path) for key in _key_paths(data)}
    if isinstance(data.get("calibration"), str):
        data["calibration"] = str((path.parent / data["calibration"]).resolve())
    if "robot" in data:
        origins = _without_robot(origins)
        data["robot"], origins["robot"] = _load_robot(data["robot"], path.parent, str(path))
        if isinstance(data["robot"], dict) and origins["robot"] == str(path):
            origins["robot_inline"] = str(path)
    if base_name is None:
        return data, origins, data.get("tasks")
    if not isinstance(base_name, str):
        raise ConfigError(str(path), "base", "must be a file name, e.g. default.yaml, or "
                          f"{resources.PREFIX}tasks/default.yaml (shipped with qp_gaze)")
    base, base_origins, kind_defaults = _resolve(
        _locate(base_name, path.parent, str(path), "base"), (*seen, path))
    merged = _merge(base, data)
    if "robot" in data:  # a robot is replaced whole, never merged with the base's robot
        merged["robot"] = data["robot"]
        base_origins = _without_robot(base_origins)
        base_origins.pop("robot_inline", None)
    return merged, {**base_origins, **origins}, kind_defaults


def _with_kind_defaults(tasks: Any, defaults: Any) -> Any:
    """Each entry of ``tasks`` whose kind is not its name, merged over the kind's entry in
    ``defaults`` (the complete file's tasks section): defaults live in one place."""
    if not isinstance(tasks, dict) or not isinstance(defaults, dict):
        return tasks
    out = dict(tasks)
    for name, entry in tasks.items():
        if not isinstance(entry, dict):
            continue
        kind = entry.get("kind", name)
        base = defaults.get(kind) if isinstance(kind, str) else None
        if kind != name and isinstance(base, dict) and base.get("kind", kind) == kind:
            out[name] = _merge({k: v for k, v in base.items() if k != "kind"}, entry)
    return out


@functools.lru_cache(maxsize=1024)
def _parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def origin_of(origins: dict[str, str], key: str) -> str:
    """The file that set the dotted ``key``: the longest recorded prefix of it (``""``: the
    task file itself)."""
    parts = key.split(".")
    for n in range(len(parts), 0, -1):
        found = origins.get(".".join(parts[:n]))
        if found is not None:
            return found
    return origins[""]


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"tasks.gaze.kp=12"`` → (["tasks", "gaze", "kp"], 12); the value is parsed as YAML."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("--set", text, "expected key.path=value, e.g. tasks.gaze.kp=12")
    try:
        parsed = _copy_tree(_parse_value(value)) if value.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError("--set", key, f"value {value!r} is not valid YAML") from exc
    return key.strip().split("."), parsed


def _apply_override(data: dict[str, Any], keys: list[str], value: Any) -> None:
    node = data
    for i, key in enumerate(keys[:-1]):
        nxt = node.get(key)
        if not isinstance(nxt, dict):
            path = ".".join(keys[: i + 1])
            raise ConfigError("--set", ".".join(keys), f"{path} is not a section of the file")
        node[key] = dict(nxt)
        node = node[key]
    node[keys[-1]] = value


def _format_validation(
    exc: ValidationError, origins: dict[str, str], overridden: list[list[str]],
    data: dict[str, Any] | None = None,
) -> ConfigError:
    err = exc.errors()[0]
    loc = [str(p) for p in err["loc"]]
    key = ".".join(loc)
    if any(loc[: len(k)] == k for k in overridden):
        file = "--set"
    else:
        file = origin_of(origins, key)
        if loc and loc[0] == "robot" and file != origins.get("robot_inline"):
            key = ".".join(loc[1:]) or "robot"  # the key inside the robot file
    kind = err["type"]
    msg = err["msg"].removeprefix("Value error, ")
    if kind == "value_error" and not loc:
        # a cross-section check: its message starts with the key it is about
        m = re.match(r"([a-z_]+(?:\.[a-z_]+)+)", msg)
        key = m.group(1) if m else key
    if kind == "extra_forbidden":
        msg = "unknown key"
        parent = _schema_at(Config, loc[:-1], data)
        if parent is not None:
            keys = sorted(k for k, f in parent.model_fields.items() if f.exclude is not True)
            msg += f"; allowed here: {', '.join(keys)}"
            if loc[0] == "tasks" and len(loc) == 3:
                msg += " (and kind)"
    elif kind == "missing" and loc and loc[-1].isdigit() and isinstance(err.get("input"), list):
        # a fixed-length vector given too few values: pydantic reports each absent position
        got = err["input"]
        absent = [e for e in exc.errors() if e["type"] == "missing"
                  and [str(p) for p in e["loc"]][:-1] == loc[:-1]]
        key = ".".join(loc[:-1])
        msg = f"needs {len(got) + len(absent)} values, got {len(got)} ({got!r})"
        more = len(exc.errors()) - len(absent)
        return ConfigError(file, key, msg + (f" [and {more} more problem(s)]" if more else ""))
    elif kind == "missing":
        msg = "missing key (every setting must be given; see tasks/default.yaml)"
    elif "input" in err and not isinstance(err["input"], (dict, list)):
        msg += f" (got {err['input']!r})"
    more = len(exc.errors()) - 1
    return ConfigError(file, key, msg + (f" [and {more} more problem(s)]" if more else ""))


def _is_model(node: Any) -> bool:
    return isinstance(node, type) and issubclass(node, BaseModel)


def _strip_optional(node: Any) -> Any:
    args = get_args(node)
    if type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0] if len(rest) == 1 else node
    return node


def _schema_at(model: type[BaseModel], loc: list[str],
               data: dict[str, Any] | None = None) -> type[BaseModel] | None:
    """The schema class at a key path; list indices and mapping keys step into the items
    (a task entry into its kind's settings class, found from ``data``)."""
    node: Any = model
    if model is Config and len(loc) >= 2 and loc[0] == "tasks":
        from qp_gaze.tasks import TASK_KINDS

        entry = ((data or {}).get("tasks") or {}).get(loc[1])
        kind = entry.get("kind", loc[1]) if isinstance(entry, dict) else None
        if kind not in TASK_KINDS:
            return None
        node, loc = TASK_KINDS[kind].Settings, loc[2:]
    for part in loc:
        node = _strip_optional(node)
        if _is_model(node):
            field = node.model_fields.get(part)
            if field is None:
                return None
            node = field.annotation
        elif get_args(node):
            node = get_args(node)[-1]  # list[X] → X, dict[str, X] → X
        else:
            return None
    node = _strip_optional(node)
    return node if _is_model(node) else None


def load_config(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Load, merge, override and validate a task file.

    Raises:
        ConfigError: naming the file, the key path and what is allowed.
    """
    path = Path(path)
    data, origins, kind_defaults = _resolve(path)
    origins[""] = str(path.resolve())
    overridden: list[list[str]] = []
    for text in overrides:
        keys, value = parse_override(text)
        if keys == ["robot"] and isinstance(value, str):
            value, origins["robot"] = _load_robot(value, Path.cwd(), "--set")
        elif keys == ["calibration"] and isinstance(value, str):
            value = str(Path(value).resolve())
            origins["calibration"] = "--set"
            overridden.append(keys)
        else:
            overridden.append(keys)
        _apply_override(data, keys, value)
    if "tasks" in data:
        data["tasks"] = _with_kind_defaults(data["tasks"], kind_defaults)
    try:
        cfg = Config.model_validate(data)
    except ValidationError as exc:
        raise _format_validation(exc, origins, overridden, data) from None
    cfg.source = path.resolve()
    cfg.robot_source = origins.get("robot", origins[""])
    cfg.robot_inline = origins.get("robot_inline") == cfg.robot_source
    cfg.origins = {k: v for k, v in origins.items() if k and k != "robot_inline"}
    cfg.overridden = [tuple(k) for k in overridden]
    _check_files(cfg)
    if cfg.calibration is not None:
        _check_calibration(cfg, origins.get("calibration", origins[""]))
    return cfg


def robot_key(cfg: Config, key: str) -> str:
    """The key path of ``key`` (relative to the robot section) as the user wrote it."""
    return f"robot.{key}" if cfg.robot_inline else key


def _check_calibration(cfg: Config, origin: str) -> None:
    """The ``calibration`` file exists and is a valid calibration (its own errors name it)."""
    from qp_gaze.calibration.apply import Calibration

    path = Path(cfg.calibration)  # type: ignore[arg-type]
    if not path.is_file():
        raise ConfigError(origin, "calibration", f"file {str(path)!r} does not exist" if not
                          path.exists() else f"{str(path)!r} is not a file; give the "
                          "calibration.yaml that qp-gaze calibrate wrote")
    Calibration.load(path)


def _check_files(cfg: Config) -> None:
    for key in ("urdf", "mjcf"):
        p = getattr(cfg.robot, key)
        if p is not None and not Path(p).is_file():
            raise ConfigError(str(cfg.robot_source), robot_key(cfg, key),
                              f"file {str(p)!r} does not exist")
