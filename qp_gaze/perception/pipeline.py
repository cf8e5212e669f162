"""Perception: from the simulated world to the controller's target estimate (r, ṙ).

Per vision frame (:meth:`Perception.observe`, at ``perception.rate_hz``):

1. **pixels** of the target in each wide camera of the stereo pair —
   ``projected``: the true target projected through the *simulated* cameras
   (``sim.camera_pose`` and ``sim.camera_intrinsics``, ground truth; the controller's own
   model for a sim without cameras)
   plus N(0, σ_px²) per image coordinate, dropped when it falls outside the image (or behind
   the camera; occlusion by the head itself is not modelled);
   ``rendered``: ``sim.render`` of both wide cameras at their width × height, then
   :func:`~qp_gaze.perception.segment.segment` (HSV threshold, largest blob);
2. **triangulation** with the *controller's* camera poses (its kinematic model, compiled:
   :class:`~qp_gaze.kernels.chain.Chain` with the wide camera frames as rows) — so kinematic
   model errors show up here, as on the robot — carried into the world by the base pose on a
   moving base (``sim.base_pose()``, the robot's estimate of it: R_wc = R_wb·R_bc,
   p_wc = R_wb·p_bc + p_wb, so the filter sees a world-fixed target stand still) — into a
   point, its stereo covariance (depth σ growing with depth², along the viewing ray) and
   whether its depth is confident (:mod:`~qp_gaze.perception.triangulate`); rays that do not
   meet ahead give a direction: a point 1 km along the cyclopean ray;
3. the **constant-velocity Kalman filter** (:class:`~qp_gaze.perception.filter.TargetFilter`)
   with that covariance (+ its floor σ_m²·I), which starts afresh
   - when the target was "lost";
   - when the measured inverse depth ŵ ± 5σ excludes the filter's own
     (:func:`~qp_gaze.perception.triangulate.depth_consistent`): a position update cannot move
     a confident depth to "far" with a measurement whose depth σ is kilometres — the target at
     4 m seen through eye pans whose zero errors make the rays diverge would otherwise stay at
     the previous step's 2 m;
   - on a direction after a direction: two direction-only measurements from a head that moved
     in between would be triangulated by the head's motion (through the model's errors) — the
     filter then holds the latest direction, ṙ = 0, until the rays meet again;
   - when the measured point is more than ``jump_deg`` from the filter's prediction, seen from
     the middle of the cameras: the target jumped (a saccade then sees the whole jump at once,
     not a smoothed one with an invented velocity).

   The frame's triangulation, filter step and these tests are one compiled call
   (:func:`stereo_frame`).

**Foveal perception** (``perception.foveal: true``; not in the paper, off by default). The paper
finds the target in the wide pair only and holds it in the centre of the narrow images — which
no wide measurement can do exactly on a real head: the narrow camera sits h = 18 mm below its
wide one and corrects that parallax with the wide pair's depth, so an eye-pan zero error Δ
(a vergence error: inverse depth off by Δ/B) leaves it f_n·(h/B)·|Δ| off (10.9 px for
|Δ| = 1.74°), and a mount error between a narrow camera and its wide one is invisible to any
loop through the wide images. With ``foveal``, step 1 also finds the target in both narrow
cameras (projected or rendered, as the wide ones) and, once both see it and their rays meet
ahead within ``foveal_max_depth_m``, step 2 triangulates the narrow pair instead of the wide
one. The point then lies on both narrow rays as the model
places them, so aiming the model's optical axes at it turns each real narrow camera onto its
own measured ray: the target lands in the narrow images' centres whatever the depth error —
what remains is the narrow pair's own vertical disparity (two narrow cameras tilted against
each other, which the shared eye tilt cannot serve both ways). The wide pair finds the target
and drives the saccades onto it; the narrow pair takes over within their 22° (a switch is a
filter restart when the two disagree by more than ``jump_deg``). Beyond
``foveal_max_depth_m`` (10 m) the wide pair stays in charge: the narrow pair's depth there is
what its model errors make of it (a target 4 m away seen at 20–40 m), and a loop through it
wound up on a head with mount errors (the eyes 20° off, the target lost: 239 px) — gated,
that head keeps the wide pair's 38 px. Costs two more projections, or two more renders
(≈ 9 ms each here), per frame.

``truth`` skips all of it: r, ṙ are the scenario's (status ``"truth"``).

Target loss (either camera misses it), with t_miss the time of
the first frame that missed it and τ = t − t_miss:

    τ < hold_s                    "held":      r = r_hold, ṙ = 0
    hold_s ≤ τ < hold_s+predict_s "predicted": r = r_hold + ṙ_hold·(τ − hold_s), ṙ = ṙ_hold
    τ ≥ hold_s + predict_s        "lost":      r = rest point, ṙ = 0 (the caller returns to rest)

where (r_hold, ṙ_hold) is the filter's estimate extrapolated to t_miss (so r is continuous from
"seen" through "held" to "predicted"). A new sighting updates the filter — after a reset if the
target was "lost" — and the status is "seen" again.

The **rest point** (also the estimate before the first sighting, status "lost") is the mean of
the eyes' virtual-link tips at the model's rest pose: for the foveated head 1 m ahead of the
narrow cameras, (1.095, 0, 1.62) m. r and ṙ are never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numba import njit

from qp_gaze.camera import PinholeCamera
from qp_gaze.config import PerceptionConfig
from qp_gaze.errors import ConfigError
from qp_gaze.kernels.chain import Chain, forward
from qp_gaze.model import HeadModel
from qp_gaze.perception.filter import TargetFilter, kalman_predict, kalman_update
from qp_gaze.perception.segment import Blob, segment_tracked
from qp_gaze.perception.triangulate import (
    FAR,
    MEET,
    NONE,
    OUT_SIZE,
    depth_consistent,
    is_confident,
    triangulate_rays,
)
from qp_gaze.perception.worker import CameraWorker

Mode = Literal["truth", "projected", "rendered"]
Status = Literal["seen", "held", "predicted", "lost", "truth"]
_NAN2 = np.full((2, 2), np.nan)
_NAN3 = np.full(3, np.nan)
_NO_NOISE = np.zeros(0)


def _intrinsics_rows(cams: tuple[PinholeCamera, ...]) -> np.ndarray:
    """(fx, fy, cx, cy, width, height) [px] per camera, (n, 6)."""
    return np.array([[c.fx, c.fy, c.cx, c.cy, c.width, c.height] for c in cams],
                    float).reshape(-1, 6)


def project_inside(camera: PinholeCamera, R: np.ndarray, p: np.ndarray,
                   x: list[float]) -> tuple[float, float] | None:
    """:func:`qp_gaze.camera.project` of the world point x [m] (3 floats) through a camera at
    pose (R, p) (world ← optical), ``inside_only``: (u, v) [px], or None where that gives NaN
    (non-finite, at or behind the image plane, outside the image) — :func:`project_rows`."""
    rows = np.empty((1, 12))
    rows[0, :9], rows[0, 9:] = np.asarray(R, float).reshape(9), np.asarray(p, float)
    k = np.array([[camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height]])
    uv = np.empty((1, 2))
    if not project_rows(rows, k, np.asarray(x, float), uv):
        return None
    return float(uv[0, 0]), float(uv[0, 1])


@njit(cache=True)
def project_rows(poses: np.ndarray, k: np.ndarray, x: np.ndarray, uv: np.ndarray) -> int:
    """uv[i] ← the pixel [px] of the world point x [m] in camera i, at pose poses[i] = [R
    (row-major), p] (world ← optical), intrinsics k[i] = (fx, fy, cx, cy, width, height); NaN
    where it is not finite, at or behind the image plane, or outside the image. Returns the
    bit mask of the cameras that see it (bit i: camera i)."""
    seen = 0
    for i in range(poses.shape[0]):
        uv[i, 0] = uv[i, 1] = np.nan
        d0, d1, d2 = x[0] - poses[i, 9], x[1] - poses[i, 10], x[2] - poses[i, 11]
        z = poses[i, 2] * d0 + poses[i, 5] * d1 + poses[i, 8] * d2  # Rᵀ (x − p), optical z
        if not math.isfinite(z) or z <= 1e-9:
            continue
        u = k[i, 0] * (poses[i, 0] * d0 + poses[i, 3] * d1 + poses[i, 6] * d2) / z + k[i, 2]
        v = k[i, 1] * (poses[i, 1] * d0 + poses[i, 4] * d1 + poses[i, 7] * d2) / z + k[i, 3]
        if 0.0 <= u < k[i, 4] and 0.0 <= v < k[i, 5]:
            uv[i, 0], uv[i, 1] = u, v
            seen |= 1 << i
    return seen


@njit(cache=True)
def add_noise(uv: np.ndarray, seen: int, noise: np.ndarray, k: np.ndarray) -> None:
    """uv[i] ← NaN for the cameras i not in the bit mask ``seen``; for those in it, in camera
    order, + the next two entries of ``noise`` [px] (none left: no noise), NaN where that falls
    outside the image (k[i] = (fx, fy, cx, cy, width, height))."""
    j = 0
    for i in range(uv.shape[0]):
        if not seen >> i & 1:
            uv[i, 0] = uv[i, 1] = np.nan
            continue
        if j + 2 > noise.shape[0]:
            continue
        u, v = uv[i, 0] + noise[j], uv[i, 1] + noise[j + 1]
        j += 2
        if 0.0 <= u < k[i, 4] and 0.0 <= v < k[i, 5]:
            uv[i, 0], uv[i, 1] = u, v
        else:
            uv[i, 0] = uv[i, 1] = np.nan


@njit(cache=True)
def extrapolate(x: np.ndarray, tau: float, r: np.ndarray, v: np.ndarray) -> None:
    """r ← r + τ·ṙ, v ← ṙ from the filter state x = [r, ṙ]: the per-tick read-out, into
    arrays made in Python (cheaper than handing back arrays numba made)."""
    for i in range(3):
        v[i] = x[3 + i]
        r[i] = x[i] + tau * x[3 + i]


@njit(cache=True)
def project_frame(q: np.ndarray, rows_f: np.ndarray, rows_i: np.ndarray, pose: np.ndarray,
                  cam_idx: np.ndarray, own: bool, sim_rows: np.ndarray, k: np.ndarray,
                  x: np.ndarray, uv: np.ndarray) -> int:
    """The model's camera poses at q (the chain's rows cam_idx, for the triangulation), then
    :func:`project_rows` of the world point x through the simulated cameras sim_rows — or, with
    ``own``, through the model's (a sim without cameras). Returns the bit mask of cameras that
    see x."""
    forward(q, rows_f, rows_i, pose)
    if own:
        for i in range(cam_idx.shape[0]):
            for j in range(12):
                sim_rows[i, j] = pose[cam_idx[i], j]
    return project_rows(sim_rows, k, x, uv)


@njit(cache=True)
def poses_to_world(pose: np.ndarray, rows: np.ndarray, R_wb: np.ndarray,
                   p_wb: np.ndarray) -> None:
    """pose[i] ← the world pose of the base-frame pose row pose[i] = [R_bc (row-major), p_bc],
    i in ``rows``: R_wc = R_wb·R_bc, p_wc = R_wb·p_bc + p_wb (a moving base: the model's
    camera poses live in the base frame, the triangulation in the world)."""
    R, p = np.empty(9), np.empty(3)
    for i in rows:
        for a in range(3):
            p[a] = p_wb[a]
            for c in range(3):
                p[a] += R_wb[a, c] * pose[i, 9 + c]
                s = 0.0
                for b in range(3):
                    s += R_wb[a, b] * pose[i, 3 * b + c]
                R[3 * a + c] = s
        pose[i, :9] = R
        pose[i, 9:12] = p


@njit(cache=True)
def stereo_frame(pose: np.ndarray, cam_idx: np.ndarray, k: np.ndarray, uv: np.ndarray,
                 sigma_px: float, out: np.ndarray, x: np.ndarray, P: np.ndarray, tau: float,
                 q: float, floor2: float, initialised: bool, direction_only: bool,
                 jump_rad: float) -> tuple[int, bool]:
    """A frame's triangulation (:func:`~qp_gaze.perception.triangulate.triangulate_rays` of
    uv through the model's poses pose[cam_idx]) and, if the filter is ``initialised``, its
    :func:`fuse_frame`. Returns (kind, whether it was fused)."""
    kind = triangulate_rays(pose, cam_idx[0], cam_idx[1], k[0, :4], k[1, :4], uv[0, 0],
                            uv[0, 1], uv[1, 0], uv[1, 1], sigma_px, out)
    if kind == NONE or not initialised:
        return kind, False
    return kind, fuse_frame(x, P, tau, q, floor2, out, kind == FAR and direction_only, pose,
                            cam_idx, jump_rad)


@njit(cache=True)
def jump_angle(pose: np.ndarray, cam_idx: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The angle [rad] between the points a and b [m] seen from the middle c of the cameras at
    the poses pose[cam_idx[0]], pose[cam_idx[1]]: acos((a − c)·(b − c) / (‖a − c‖‖b − c‖))
    (the denominator 1 where it is 0)."""
    i0, i1 = cam_idx[0], cam_idx[1]
    dot = na = nb = 0.0
    for i in range(3):
        c = 0.5 * (pose[i0, 9 + i] + pose[i1, 9 + i])
        ai, bi = a[i] - c, b[i] - c
        dot += ai * bi
        na += ai * ai
        nb += bi * bi
    den = math.sqrt(na) * math.sqrt(nb)
    cos = dot / (den if den != 0.0 else 1.0)
    return math.acos(max(-1.0, min(1.0, cos)))


@njit(cache=True)
def fuse_frame(x: np.ndarray, P: np.ndarray, tau: float, q: float, floor2: float,
               out: np.ndarray, direction_again: bool, pose: np.ndarray, cam_idx: np.ndarray,
               jump_rad: float) -> bool:
    """One frame's filter step in one compiled call: predict x, P by τ [s] (q = σ_a²), then
    fuse the triangulation ``out`` (:func:`~qp_gaze.perception.triangulate.triangulate_rays`)
    with R = floor2·I + its covariance — unless its inverse depth excludes the prediction's
    (:func:`~qp_gaze.perception.triangulate.depth_consistent`), it is a direction after a
    direction (``direction_again``), or the target jumped: the measured point is more than
    ``jump_rad`` from the prediction, seen from the middle of the cameras (:func:`jump_angle`,
    this frame's model poses) — a jump, not a fast target, is not smoothed over many frames
    (which would invent a velocity a saccade would chase). Then False, and the caller starts
    the filter afresh."""
    kalman_predict(x, P, tau, q)
    if direction_again or not depth_consistent(x, P, out):
        return False
    if jump_angle(pose, cam_idx, out[0:3], x[0:3]) > jump_rad:
        return False
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = out[3 + 3 * i + j] + (floor2 if i == j else 0.0)
    kalman_update(x, P, out[0:3], R)
    return True


@dataclass(frozen=True)
class Estimate:
    """What the controller gets at time t.

    Attributes:
        t: time [s].
        r: target position [m], world; never NaN.
        rdot: target velocity [m/s], world; never NaN.
        status: "seen" | "held" | "predicted" | "lost" | "truth".
        uv: pixels [px] of the target in the wide cameras ``cameras``, one (u, v) row per
            camera — (2, 2), (0, 2) in truth mode — at the latest vision frame; NaN rows where
            not seen. The frame's own array, shared by every estimate until the next frame:
            read it, do not write it.
        triangulation_residual_m: ray-to-ray distance [m] at the latest frame (NaN if none).
        cameras: names of the wide cameras, in the rows' order (empty in truth mode).
        depth_sigma_m: σ of the latest frame's triangulated depth [m]
            (:mod:`~qp_gaze.perception.triangulate`; NaN if none).
        depth_confident: whether that depth was bounded (ŵ − 3σ_ŵ > 0); rays that do not meet
            ahead give only a direction (a point 1 km away along it).
        foveal: the latest frame's point was triangulated by the narrow pair
            (``perception.foveal``: both narrow cameras saw the target), not the wide one.
    """

    t: float
    r: np.ndarray
    rdot: np.ndarray
    status: Status
    uv: np.ndarray
    triangulation_residual_m: float
    cameras: tuple[str, ...]
    depth_sigma_m: float = float("nan")
    depth_confident: bool = False
    foveal: bool = False


@dataclass(frozen=True)
class Observation(Estimate):
    """The result of one vision frame: the :class:`Estimate` at the frame's time, plus the raw
    triangulated point ``r_measured`` [m] (NaN if the frame gave none), the blob sizes
    ``pixel_count`` per wide camera (rendered mode; 0 if not seen or not rendered) and, with
    ``perception.foveal``, the target's pixels in the narrow cameras ``narrow_uv`` [px] (NaN
    rows where not seen; (0, 2) without)."""

    r_measured: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    pixel_count: tuple[int, ...] = ()
    narrow_uv: np.ndarray = field(default_factory=lambda: np.full((0, 2), np.nan))


class Perception:
    """Target estimation at the vision rate, read out at the control rate.

    Args:
        mode: "truth" | "projected" | "rendered".
        model: the controller's :class:`HeadModel` (its camera poses are used to triangulate;
            :meth:`observe` calls ``model.update(q)``).
        filter: the Kalman filter on the triangulated point.
        hsv_low, hsv_high, min_blob_px: colour segmentation (rendered mode).
        pixel_noise_px: σ of the Gaussian pixel noise [px] (projected mode).
        hold_s, predict_s: loss handling [s] (see the module docstring).
        seed: seed of the pixel-noise generator.
    """

    def __init__(
        self,
        mode: Mode,
        model: HeadModel,
        filter: TargetFilter,
        hsv_low: tuple[float, float, float],
        hsv_high: tuple[float, float, float],
        min_blob_px: int,
        pixel_noise_px: float,
        hold_s: float,
        predict_s: float,
        seed: int = 0,
        jump_deg: float = 180.0,
        foveal: bool = False,
        foveal_max_depth_m: float = 10.0,
    ) -> None:
        self.mode: Mode = mode
        self.model = model
        self.filter = filter
        self.hsv_low = tuple(float(x) for x in hsv_low)
        self.hsv_high = tuple(float(x) for x in hsv_high)
        self.min_blob_px = int(min_blob_px)
        self.pixel_noise_px = float(pixel_noise_px)
        self.hold_s = float(hold_s)
        self.predict_s = float(predict_s)
        self.jump_rad = math.radians(jump_deg)
        self.seed = int(seed)
        wides = tuple(e.wide for e in model.eyes if e.wide is not None)
        if mode != "truth" and (len(model.eyes) != 2 or len(wides) != 2):
            have = ", ".join(f"{e.name} (narrow {e.narrow!r}, wide {e.wide!r})"
                             for e in model.eyes)
            raise ConfigError(
                "perception", "perception.mode",
                f"mode {mode!r} triangulates with a wide-angle stereo pair (two eyes, each with "
                f"a `wide` camera), but this robot has no wide stereo pair (eyes: {have}); "
                "allowed for this robot: truth")
        self.cameras: tuple[str, ...] = wides if mode != "truth" else ()
        self.intrinsics: tuple[PinholeCamera, ...] = tuple(model.cameras[c] for c in self.cameras)
        # foveal: the narrow pair too, triangulated once both see the target (module docstring)
        self.foveal = bool(foveal) and mode != "truth"
        self.foveal_max_depth_m = float(foveal_max_depth_m)
        self.narrow: tuple[str, ...] = (tuple(e.narrow for e in model.eyes) if self.foveal
                                        else ())
        # the cameras' poses in the controller's model: the compiled chain with the camera
        # frames as its tip rows (tested against pinocchio to 1e-12, tests/test_kernels.py)
        pm = model.pin_model
        frames = (*self.cameras, *self.narrow)
        self._chain = Chain.from_pinocchio(
            pm, {name: i for i, name in enumerate(model.names)},
            [pm.getFrameId(c) for c in frames])
        n_rows = self._chain.rows_f.shape[0]
        first = n_rows - len(frames)
        self._cam_idx = np.arange(first, first + len(self.cameras))  # their rows
        self._fov_idx = np.arange(first + len(self.cameras), n_rows)
        self._k = _intrinsics_rows(self.intrinsics)
        self._k_fov = _intrinsics_rows(tuple(model.cameras[c] for c in self.narrow))
        self._sim_k: dict[tuple[int, tuple[str, ...]], np.ndarray] = {}  # a sim's own
        # intrinsics, where it has them
        self._tri = np.empty(OUT_SIZE)
        self._sim_rows = np.empty((len(self.cameras), 12))
        self._sim_rows_fov = np.empty((len(self.narrow), 12))
        self.rest_point = self._rest_point(model)
        self._worker: CameraWorker | None = None  # renders self.cameras[0] (see prepare)
        self._worker_sim: Any = None
        self.reset()

    @classmethod
    def from_config(cls, cfg: PerceptionConfig, model: HeadModel, *, seed: int = 0) -> Perception:
        """Build from the ``perception:`` section.

        Raises:
            ConfigError: projected/rendered mode on a robot without a wide stereo pair.
        """
        return cls(
            mode=cfg.mode, model=model,
            filter=TargetFilter(**cfg.filter.model_dump()),
            hsv_low=cfg.hsv_low, hsv_high=cfg.hsv_high, min_blob_px=cfg.min_blob_px,
            pixel_noise_px=cfg.pixel_noise_px, hold_s=cfg.hold_s, predict_s=cfg.predict_s,
            seed=seed, jump_deg=cfg.jump_deg, foveal=cfg.foveal,
            foveal_max_depth_m=cfg.foveal_max_depth_m,
        )

    @staticmethod
    def _rest_point(model: HeadModel) -> np.ndarray:
        """Mean of the eyes' tips at the rest pose [m] (the model's q is restored)."""
        q_saved = model.q.copy()
        model.update(model.rest)
        point = model.tips().reshape(-1, 3).mean(axis=0)
        model.update(q_saved)
        return point

    def reset(self) -> None:
        """Forget the target (filter, loss timers, truth, pixel-noise generator)."""
        self.filter.reset()
        self.rng = np.random.default_rng(self.seed)
        self._t_miss: float | None = None
        self._hold = (self.rest_point.copy(), np.zeros(3))
        self._truth: tuple[float, np.ndarray, np.ndarray] | None = None
        self._uv = _NAN2[: len(self.cameras)].copy()
        self._last_bbox: list[tuple[int, int, int, int] | None] = [None, None, None, None]
        self._foveal_frame = False  # the latest frame's point came from the narrow pair
        self._residual = float("nan")
        self._depth = (float("nan"), False)
        self._direction_only = False  # the filter holds only a direction (started from FAR)
        self.last_observation: Observation | None = None

    # ------------------------------------------------------------------ parallel rendering

    def prepare(self, sim: Any) -> None:
        """Get ready to observe ``sim``: in rendered mode with a sim that can be mirrored
        (``render_state``, i.e. MuJoCo), start a worker process that renders and segments the
        first wide camera while this process does the second — the same pixels and blobs,
        in about half the time on two cores (:mod:`~qp_gaze.perception.worker`). Nothing in
        the other modes; frames of another sim are rendered here, both cameras.

        Raises:
            RuntimeError: the worker did not start.
        """
        if self.mode != "rendered" or not callable(getattr(sim, "render_state", None)):
            return
        if self._worker is not None and self._worker.alive and self._worker_sim is sim:
            return
        self.close()
        cam = self.intrinsics[0]
        self._worker = CameraWorker(sim.model, self.cameras[0], cam.width, cam.height,
                                    self.hsv_low, self.hsv_high, self.min_blob_px)
        self._worker_sim = sim

    def close(self) -> None:
        """Stop the render worker, if any (rendering then happens here; idempotent)."""
        if self._worker is not None:
            self._worker.close()
        self._worker, self._worker_sim = None, None

    # ------------------------------------------------------------------ vision frame

    def observe(
        self,
        t: float,
        q: np.ndarray | None,
        sim: Any,
        true_target: np.ndarray,
        true_rdot: np.ndarray | None = None,
    ) -> Observation:
        """Process one vision frame at time t [s].

        Args:
            t: time of the frame [s].
            q: the controller's configuration (head joints, optionally followed by the virtual
                lengths); unused in truth mode.
            sim: the simulation (``camera_pose`` for projected, ``render`` for rendered mode);
                unused in truth mode.
            true_target: the scenario's r [m] (projected and truth modes; ignored when
                rendered — the sim's target must already be there, ``sim.set_target``).
            true_rdot: the scenario's ṙ [m/s] (truth mode; zeros if None).
        """
        t = float(t)
        if self.mode == "truth":
            r = np.asarray(true_target, float).reshape(3).copy()
            v = np.zeros(3) if true_rdot is None else np.asarray(true_rdot, float).reshape(3)
            self._truth = (t, r, v.copy())
            obs = Observation(t, r, v.copy(), "truth", self._uv, float("nan"), ())
            self.last_observation = obs
            return obs

        if q is None:
            raise ValueError(f"perception mode {self.mode!r} needs the configuration q")
        chain, f, out = self._chain, self.filter, self._tri
        uv_n = _NAN2
        if self.mode == "projected":
            target, qf = np.asarray(true_target, float), self._full_q(q)
            uv = self._pixels_projected(sim, target, qf, self.cameras, self._cam_idx, self._k,
                                        self._sim_rows)
            if self.foveal:
                uv_n = self._pixels_projected(sim, target, qf, self.narrow, self._fov_idx,
                                              self._k_fov, self._sim_rows_fov)
            counts = (0, 0)
        else:
            forward(self._full_q(q), chain.rows_f, chain.rows_i, chain.pose)
            uv, counts = self._pixels_rendered(sim)
            if self.foveal:
                uv_n = self._narrow_rendered(sim)
        if getattr(sim, "base_moving", False):  # the model's poses are in the base frame
            R_wb, p_wb = sim.base_pose()
            poses_to_world(chain.pose, self._cam_idx, R_wb, p_wb)
            if self.foveal:
                poses_to_world(chain.pose, self._fov_idx, R_wb, p_wb)
        # foveal: the narrow pair's point once both narrow cameras see the target
        fov = self.foveal and bool(np.isfinite(uv_n).all())
        if fov:  # … and meet ahead within foveal_max_depth_m (the module docstring)
            kn = triangulate_rays(chain.pose, self._fov_idx[0], self._fov_idx[1],
                                  self._k_fov[0, :4], self._k_fov[1, :4], uv_n[0, 0],
                                  uv_n[0, 1], uv_n[1, 0], uv_n[1, 1], f.pixel_sigma_px, out)
            fov = kn == MEET and out[15] <= self.foveal_max_depth_m
        idx, k, uv_t = (self._fov_idx, self._k_fov, uv_n) if fov else (self._cam_idx, self._k,
                                                                        uv)

        r_meas = _NAN3
        residual = depth_sigma = float("nan")
        confident = False
        # a sighting after "lost" starts afresh (not fused: fused=False below)
        initialised = f.initialised and self._status_at(t) != "lost"
        if initialised and t < f.t - 1e-12 and np.isfinite(uv).all():
            raise ValueError(f"frame at t = {t} s, before the filter's time {f.t} s")
        x, P = f.state_arrays()
        kind, fused = stereo_frame(
            chain.pose, idx, k, uv_t, f.pixel_sigma_px, out, x, P,
            max(t - f.t, 0.0) if initialised else 0.0, f.accel_sigma_m_s2**2,
            f.meas_sigma_m**2, initialised, self._direction_only, self.jump_rad)
        if kind != NONE:  # NONE where a camera did not see the target (NaN pixels)
            r_meas = out[0:3].copy()
            residual, depth_sigma = float(out[12]), float(out[16])
            confident = is_confident(kind, float(out[13]), float(out[14]))
            if fused:
                f.t = max(t, f.t)
                self._direction_only = self._direction_only and kind == FAR
            else:  # first sighting, elsewhere in depth than the filter believes, a direction
                # after a direction, or a jump (fuse_frame): start afresh on this measurement
                f.reset()
                self._direction_only = kind == FAR
                f.update(t, r_meas, out[3:12].reshape(3, 3))
            self._t_miss = None
        elif self._t_miss is None and f.initialised:
            self._t_miss = t
            self._hold = f.estimate(t)
        self._uv = uv
        self._residual = residual
        self._depth = (depth_sigma, confident)
        self._foveal_frame = fov and kind != NONE
        r, v, status = self._rv(t)
        obs = Observation(t, r, v, status, uv, residual, self.cameras, depth_sigma, confident,
                          self._foveal_frame, r_meas if kind != NONE else _NAN3.copy(), counts,
                          uv_n.copy() if self.foveal else _NAN2[:0].copy())
        self.last_observation = obs
        return obs

    def _full_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, float)
        m = self.model
        if q.shape == (m.nq,):
            return q
        if q.shape == (m.n_joints,):
            return np.concatenate([q, m.rest[m.n_joints:]])
        raise ValueError(f"q needs {m.n_joints} (head) or {m.nq} (head + virtual) entries, "
                         f"got shape {q.shape}")

    def _pixels_projected(self, sim: Any, target: np.ndarray, q: np.ndarray,
                          names: tuple[str, ...], cam_idx: np.ndarray, k: np.ndarray,
                          rows: np.ndarray) -> np.ndarray:
        """The target's pixels in the *simulated* cameras ``names`` (the wide pair, or the
        narrow one; MuJoCo's own poses and, where it has them, intrinsics; the model's for a sim
        without cameras), NaN where outside, behind or occluded, plus noise; the model's camera
        poses at q into the chain's rows cam_idx (intrinsics k, the sim's poses into rows)."""
        view = getattr(sim, "camera_view", None)
        own, sees = False, -1
        if callable(view):  # poses and line-of-sight checks in one call (MuJoCo)
            sees = view(names, rows)
        elif callable(getattr(sim, "camera_pose", None)):
            for i, name in enumerate(names):
                R, p = sim.camera_pose(name)
                rows[i, :9], rows[i, 9:] = R.reshape(9), p
        else:
            own = True
        intrinsics = getattr(sim, "camera_intrinsics", None)
        if callable(intrinsics):  # what the simulated cameras render with (ground truth)
            key = (id(sim), names)
            k = self._sim_k.get(key)
            if k is None:
                k = self._sim_k[key] = _intrinsics_rows(tuple(intrinsics(n) for n in names))
        c = self._chain
        uv = np.empty((len(names), 2))
        seen = project_frame(q, c.rows_f, c.rows_i, c.pose, cam_idx, own, rows, k, target, uv)
        if not seen:
            return uv
        seen &= sees  # occluded cameras: the line of sight is blocked
        visible = getattr(sim, "target_visible", None) if sees < 0 else None
        if visible is not None:  # a sim without camera_view: its line-of-sight check
            for i, name in enumerate(names):
                if seen >> i & 1 and not visible(name):
                    seen &= ~(1 << i)
        # the noise of the cameras that see it, in camera order (one draw: the same numbers)
        n_seen = bin(seen).count("1") if self.pixel_noise_px > 0 else 0
        noise = self.rng.normal(0.0, self.pixel_noise_px, 2 * n_seen) if n_seen else _NO_NOISE
        add_noise(uv, seen, noise, k)
        return uv

    def _pixels_rendered(self, sim: Any) -> tuple[np.ndarray, tuple[int, ...]]:
        if not callable(getattr(sim, "render", None)):
            raise ConfigError("perception", "perception.mode",
                              "mode 'rendered' needs a simulation that renders cameras "
                              "(sim.kind: mujoco); allowed with sim.kind kinematic: truth, "
                              "projected")
        uv = _NAN2.copy()
        counts = [0, 0]
        worker = self._worker
        parallel = worker is not None and worker.alive and self._worker_sim is sim
        if parallel:  # camera 0 in the worker, meanwhile camera 1 here
            worker.submit(sim.render_state(), self._last_bbox[0])
        blobs: list[Blob | None] = [None, None]
        for i, (name, cam) in enumerate(zip(self.cameras, self.intrinsics, strict=True)):
            if i == 0 and parallel:
                continue
            blobs[i] = self._render_blob(sim, name, cam, i)
        if parallel:
            blobs[0] = worker.result()[0]
        for i, blob in enumerate(blobs):
            self._last_bbox[i] = blob.bbox if blob is not None else None
            if blob is not None:
                uv[i] = blob.uv
                counts[i] = blob.pixel_count
        return uv, tuple(counts)

    def _narrow_rendered(self, sim: Any) -> np.ndarray:
        """The target's pixels [px] in the two narrow cameras, rendered and segmented here (as
        the wide ones; NaN rows where not seen)."""
        uv = _NAN2.copy()
        for i, name in enumerate(self.narrow):
            blob = self._render_blob(sim, name, self.model.cameras[name], 2 + i)
            self._last_bbox[2 + i] = blob.bbox if blob is not None else None
            if blob is not None:
                uv[i] = blob.uv
        return uv

    def _render_blob(self, sim: Any, name: str, cam: PinholeCamera, slot: int) -> Blob | None:
        """Camera ``name`` rendered here and segmented, searched first where its last blob was
        (``_last_bbox[slot]``; the caller records the new one)."""
        image = sim.render(name, cam.width, cam.height, skybox=False)
        return segment_tracked(image, self._last_bbox[slot], self.hsv_low, self.hsv_high,
                               self.min_blob_px)

    # ------------------------------------------------------------------ control-rate readout

    def _status_at(self, t: float) -> Status:
        if self.mode == "truth":
            return "truth" if self._truth is not None else "lost"
        if not self.filter.initialised:
            return "lost"
        if self._t_miss is None:
            return "seen"
        tau = t - self._t_miss
        if tau < self.hold_s:
            return "held"
        if tau < self.hold_s + self.predict_s:
            return "predicted"
        return "lost"

    def estimate(self, t: float) -> Estimate:
        """(r, ṙ) for the controller at time t [s] (see the module docstring for the status)."""
        t = float(t)
        r, v, status = self._rv(t)
        return Estimate(t, r, v, status, self._uv, self._residual, self.cameras, *self._depth,
                        self._foveal_frame)

    def _rv(self, t: float) -> tuple[np.ndarray, np.ndarray, Status]:
        status = self._status_at(t)
        if status == "seen":
            r, v = np.empty(3), np.empty(3)
            extrapolate(self.filter.state_arrays()[0], t - self.filter.t, r, v)
            return r, v, status
        if status == "truth":
            assert self._truth is not None
            t0, r0, v0 = self._truth
            return r0 + (t - t0) * v0, v0.copy(), status  # exact at t0, linear in between
        if status == "held":
            return self._hold[0].copy(), np.zeros(3), status
        if status == "predicted":
            assert self._t_miss is not None
            r0, v0 = self._hold
            return r0 + (t - self._t_miss - self.hold_s) * v0, v0.copy(), status
        return self.rest_point.copy(), np.zeros(3), status
