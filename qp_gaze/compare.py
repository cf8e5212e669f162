"""``qp-gaze compare``: every experiment of the paper in every mode, one report.

Writes ``DIR/report.md`` (tables and PNG figures in the paper's manner) and
``DIR/summary.json`` (every run's summary, keyed by experiment and case). ``quick`` runs short
versions (for the tests): shorter durations, fewer perturbed heads, the same code paths.

The studies of many independent runs (the perturbed heads) go through the sweep engine
(:mod:`qp_gaze.sweep`): on ``workers`` local processes (default: every core), or on the Dask
cluster at ``address``; the same runs, the same numbers, in any order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from qp_gaze.config import Config
from qp_gaze.errors import ConfigError
from qp_gaze.experiment import Result, run_experiment
from qp_gaze.metrics import steady_mask, write_atomic
from qp_gaze.model import HeadModel
from qp_gaze.report import (
    HUMAN_PEAK_DEG_S,
    PAPER_TABLE_I,
    eye_neck_figure,
    histogram_figure,
    joints_figure,
    main_sequence_figure,
    md_table,
    pixel_figure,
    sweep_figure,
)
from qp_gaze.resources import TASKS
from qp_gaze.sim.model_errors import ModelErrors, joint_offsets
from qp_gaze.sweep.engine import Engine, Job
from qp_gaze.sweep.point import Point, PointResult, prepare, run_point
from qp_gaze.system import build_model

CLOSED_LOOP = ["sim.kind=mujoco", "perception.mode=rendered"]


@dataclass
class Case:
    label: str
    mode: str
    overrides: list[str] = field(default_factory=list)


def _vergence_error_deg(cfg: Config, m: HeadModel) -> float:
    """The simulated head's eye-pan zero error, right − left [deg] (0 without such joints),
    from the run's ``model_errors`` (the offsets the MuJoCo sim draws; ``m``: its model)."""
    if not {"left_eye_pan", "right_eye_pan"} <= set(m.joint_names):
        return 0.0
    errors = ModelErrors(**cfg.model_errors.model_dump())
    offsets = joint_offsets(len(m.joint_names), errors)
    return float(np.degrees(offsets[m.index("right_eye_pan")] - offsets[m.index("left_eye_pan")]))


def _parallax_geometry(m: HeadModel) -> tuple[float, float, float] | None:
    """(f_n [px], h [m], B [m]) of the controller's model at rest: the narrow cameras' focal
    length, the wide-to-narrow offset of the first eye, the wide baseline."""
    if len(m.eyes) != 2 or any(e.wide is None for e in m.eyes):
        return None
    m.update(m.rest)
    left, right = m.eyes
    h = float(np.linalg.norm(m.camera_pose(left.wide)[1] - m.camera_pose(left.narrow)[1]))
    base = float(np.linalg.norm(m.camera_pose(left.wide)[1] - m.camera_pose(right.wide)[1]))
    return m.cameras[left.narrow].fx, h, base


def _narrow_max(summary: dict[str, Any]) -> float:
    vals = [v["max_px"] for k, v in summary["pixel_error"].items() if "narrow" in k]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else float("nan")


# --------------------------------------------------------------------------- calibration study

SWEEP_PROJECTED = ["perception.mode=projected", "perception.pixel_noise_px=0.0",
                   "scenario.dwell_s=1.5", "run.duration_s=7.5", "run.settle_s=1.0"]
SWEEP_QUICK = ["scenario.dwell_s=1.2", "run.duration_s=6.0"]


def disparity_floor_px(cfg: Config, truth: Any, points_w: np.ndarray) -> float:
    """The least worst narrow-image error [px] the true head can have on ``points_w``: half
    its eyes' vertical disparity there, ``f_y·tan(|Δ|/2)``, the worst point's.

    Δ = (e_R − e_L) − (ê_R − ê_L): e_i the angle of eye i's narrow centre ray to the plane
    normal to its pan axis (no pan changes it, and both eyes tilt together), ê_i the angle
    the point needs from that camera — ê_R − ê_L ≈ −h/d for camera centres h apart along the
    pan axes, which no joint changes either (the neck moves the point, to first order, alike
    for both eyes). Evaluated at rest (the sweep's points are straight ahead). NaN for a head
    without two parallel-pan eyes. ``truth``: the head's perfect calibration.
    """
    from qp_gaze.calibration.apply import pan_axes, vertical_disparity_rad

    m = HeadModel.from_config(cfg.robot, cfg.limits, calibration=truth)
    text = truth.apply_to_urdf(Path(cfg.robot.urdf).read_text(encoding="utf-8"),
                               list(m.joint_names))
    eyes = [(e.name, e.narrow) for e in m.eyes]
    axes = pan_axes(text, eyes)
    have = vertical_disparity_rad(text, eyes, m.cameras)  # e_R − e_L (angles: any frame)
    if axes is None or have is None:
        return float("nan")
    m.update(m.rest)
    poses = [m.camera_pose(e.narrow) for e in m.eyes]
    a = [R @ ax for (R, _), ax in zip(poses, axes, strict=True)]
    fy = float(np.mean([m.cameras[e.narrow].fy for e in m.eyes]))
    worst = 0.0
    for P in np.atleast_2d(points_w):
        need = []
        for (_, c), ax in zip(poses, a, strict=True):
            v = P - c
            need.append(float(np.arcsin(np.clip(ax @ v / np.linalg.norm(v), -1.0, 1.0))))
        delta = have - (need[1] - need[0])
        worst = max(worst, fy * float(np.tan(abs(delta) / 2.0)))
    return worst


def calibrated_head(seed: int, out: Path, poses: int = 20, quick: bool = False,
                    rendered: bool = False, workers: int | None = 0) -> dict[str, Any]:
    """Head ``seed`` of the calibration study (:data:`~qp_gaze.sim.model_errors.STUDY_ERRORS`):
    calibrated from its own rendered chessboards, then the distance sweep without, with its
    calibration and with a perfect one (its true errors), projected perception — and with
    ``rendered``, the rendered closed loop with and without its calibration too. Returns the
    worst narrow-image errors [px] and the calibration's figures. Writes the calibration to
    ``out/head_<seed>/`` (a pool can run heads in parallel: nothing is shared)."""
    import time

    from qp_gaze.calibration.apply import Calibration
    from qp_gaze.calibration.run import Options, calibrate
    from qp_gaze.calibration.truth import perfect_calibration
    from qp_gaze.config import load_config
    from qp_gaze.sim.model_errors import study_overrides
    from qp_gaze.system import build

    errs = study_overrides(seed)
    d = Path(out) / f"head_{seed:03d}"
    t0 = time.perf_counter()
    res = calibrate(TASKS / "default.yaml", errs, d, None,
                    Options(poses=poses, workers=workers, progress=False))
    seconds = time.perf_counter() - t0
    cfg = load_config(TASKS / "default.yaml", [*errs, "sim.kind=mujoco"])
    system = build(cfg)
    try:
        perfect = perfect_calibration(
            system.sim, Path(cfg.robot.urdf).read_text(encoding="utf-8"),
            system.model.joint_names, list(system.model.cameras),
            Calibration.load(res.calibration_path).robot)
    finally:
        system.sim.close()
    perfect.write(d / "perfect_calibration.yaml", "# the simulated head's true errors "
                  "(qp-gaze compare's reference; no calibration gets these)\n")
    floor_px = disparity_floor_px(cfg, perfect, np.asarray(
        load_config(TASKS / "distance_sweep.yaml").scenario.points_m, float))
    base = [*CLOSED_LOOP, *SWEEP_PROJECTED, *(SWEEP_QUICK if quick else []), *errs]
    out_px: dict[str, float] = {}
    for label, extra in (("uncalibrated", []),
                         ("calibrated", [f"calibration={res.calibration_path}"]),
                         ("perfect", [f"calibration={d / 'perfect_calibration.yaml'}"])):
        run = run_experiment(TASKS / "distance_sweep.yaml", [*base, *extra], mode="qp")
        out_px[label] = _narrow_max(run.summary)
    if rendered:
        rbase = [*CLOSED_LOOP, *(["scenario.dwell_s=1.2", "run.duration_s=6.0",
                                  "run.settle_s=1.0"] if quick else []), *errs]
        for label, extra in (("rendered uncalibrated", []),
                             ("rendered calibrated", [f"calibration={res.calibration_path}"])):
            run = run_experiment(TASKS / "distance_sweep.yaml", [*rbase, *extra], mode="qp")
            out_px[label] = _narrow_max(run.summary)
    t = res.summary["truth"]
    narrow = [c for c in t["intrinsics"] if "narrow" in c]
    wide = [c for c in t["intrinsics"] if "wide" in c]
    zeros = [abs(float(np.degrees(v["error"]))) for k, v in t["parameters"].items()
             if k.startswith("zero:") and v["identified"]]
    calib = {
        "seconds": seconds,
        "rms_px": max(c["reprojection_rms_px"] for c in res.summary["cameras"].values()),
        "focal_pct": max(abs(d_["calibrated"][k]) for d_ in t["intrinsics"].values()
                         for k in ("fx_pct", "fy_pct")),
        "principal_narrow_px": max(abs(t["intrinsics"][c]["calibrated"][k]) for c in narrow
                                   for k in ("cx_px", "cy_px")),
        "principal_wide_px": max(abs(t["intrinsics"][c]["calibrated"][k]) for c in wide
                                 for k in ("cx_px", "cy_px")),
        "wide_narrow_rotation_deg": max(v["calibrated"]["rotation_deg"]
                                        for v in t["wide_narrow"].values()),
        "wide_narrow_across_mm": max(v["calibrated"]["across_mm"]
                                     for v in t["wide_narrow"].values()),
        "wide_narrow_along_mm": max(v["calibrated"]["along_mm"]
                                    for v in t["wide_narrow"].values()),
        "mapping_max_px": max(z["max_px"] for v in t["mapping"].values()
                              for z in v["calibrated"].values()),
        "mapping_centre_px": max(z["centre_px"] for v in t["mapping"].values()
                                 for z in v["calibrated"].values()),
        "relative_rotation_deg": max(v["calibrated"]["rotation_max_deg"]
                                     for v in t["relative_poses"].values()),
        "identified_zero_error_deg": max(zeros) if zeros else float("nan"),
    }
    result = {"seed": seed, "narrow_max_px": out_px, "floor_px": floor_px,
              "calibration": calib}
    write_atomic(d / "result.json", json.dumps(result, indent=1, default=float) + "\n")
    return result


def vor_stops_helping_ms(latencies_ms: list[float], vor_px: list[float], alone_px: float
                         ) -> float | None:
    """The IMU latency [ms] at which the VOR's error reaches the visual loop's alone, linearly
    interpolated between the sweep's points (None: it stays below over the sweep)."""
    for k, (ms, px) in enumerate(zip(latencies_ms, vor_px, strict=True)):
        if px >= alone_px:
            if k == 0:
                return float(ms)
            m0, p0 = latencies_ms[k - 1], vor_px[k - 1]
            return float(m0 + (ms - m0) * (alone_px - p0) / (px - p0))
    return None


EXPERIMENTS = ("distance_sweep", "nodding", "joint_limits", "far_targets", "saccades",
               "moving_base", "model_errors", "calibration")


def _calibrated_head_job(args: tuple[Any, ...]) -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    return calibrated_head(*args)


class Compare:
    """``only``: the experiments to run (:data:`EXPERIMENTS`; None: all). ``heads``,
    ``rendered_heads``: the calibration study's size (None: 100 and 10, ``quick`` 1 and 1).
    ``workers``, ``address``: the sweep engine's (:mod:`qp_gaze.sweep`) for the studies of
    many heads."""

    def __init__(self, out: Path, quick: bool = False, progress: bool = True,
                 workers: int | None = None, address: str | None = None,
                 only: list[str] | None = None, heads: int | None = None,
                 rendered_heads: int | None = None) -> None:
        self.out = Path(out)
        self.quick = quick
        self.progress = progress
        self.only = list(EXPERIMENTS if only is None else only)
        for name in self.only:
            if name not in EXPERIMENTS:
                raise ConfigError("--only", "", f"unknown experiment {name!r}; allowed: "
                                  + ", ".join(EXPERIMENTS))
        n, m = self._study_size(quick, heads, rendered_heads)
        if n < 1:
            raise ConfigError("--heads", "", f"must be 1 or more, got {n}")
        if not 0 <= m <= n:
            raise ConfigError("--rendered-heads", "", f"must be 0 to --heads ({n}), got {m}")
        self.n_heads, self.n_rendered = n, m
        self.summary: dict[str, Any] = {"quick": quick, "args": self.args()}
        self.sections: list[str] = []
        self._bar = None
        self.engine = Engine(workers, address)  # started at its first job

    # ------------------------------------------------------------------ running

    def _run(self, experiment: str, case: Case, tasks: str, extra: list[str],
             render: bool = False) -> Result:
        # --quick renders only where asked (one case) and projects elsewhere: same pipeline
        # after the pixels, a fraction of the time.
        fast = ["perception.mode=projected"] if self.quick and not render else []
        res = run_experiment(TASKS / tasks, [*CLOSED_LOOP, *fast, *extra, *case.overrides],
                             mode=case.mode, label=f"{experiment}: {case.label}")
        self.summary.setdefault(experiment, {})[case.label] = res.summary
        if self._bar is not None:
            self._bar.update()
        return res

    def _run_points(self, points: list[Point]) -> list[PointResult]:
        """Run independent points on the engine (in parallel); their results in order.

        Raises:
            the first failed point's exception (after every point has run).
        """
        jobs = [Job(str(i), run_point, (p,), cores=p.cores) for i, p in enumerate(points)]
        return self._run_jobs(jobs, "runs", lambda k: str(points[k].overrides))

    def _run_jobs(self, jobs: list[Job], noun: str, describe: Callable[[int], str]
                  ) -> list[Any]:
        """Run ``jobs`` (keys "0", "1", …) on the engine; their values in key order. If any
        failed: the first failed job's exception (after every job has run), or a RuntimeError
        naming it by ``describe(key)``."""
        results: dict[int, Any] = {}
        failed = []
        for outcome in self.engine.run(jobs):
            if outcome.status == "ok":
                results[int(outcome.key)] = outcome.value
            else:
                failed.append(outcome)
            if self._bar is not None:
                self._bar.update()
        if failed:
            first = min(failed, key=lambda o: int(o.key))
            if first.exception is not None:
                raise first.exception
            raise RuntimeError(f"{len(failed)} of {len(jobs)} {noun} failed; the first "
                               f"({describe(int(first.key))}): {first.error}")
        return [results[i] for i in range(len(jobs))]

    def _quick(self, full: list[str], quick: list[str]) -> list[str]:
        return quick if self.quick else full

    # ------------------------------------------------------------------ experiments

    def distance_sweep(self) -> None:
        cases = [Case("qp", "qp"), Case("pinv", "pinv"), Case("placo", "placo"),
                 Case("qp, projected perception", "qp", ["perception.mode=projected"])]
        extra = self._quick([], ["scenario.dwell_s=1.2", "run.duration_s=6.0",
                                 "run.settle_s=1.0"])
        results = {c.label: self._run("distance_sweep", c, "distance_sweep.yaml", extra,
                                      render=c.label == "qp") for c in cases}
        rows = []
        for k, d in enumerate(PAPER_TABLE_I["distance_cm"]):
            row: list[Any] = [d, f"{PAPER_TABLE_I['u_px'][k]}, {PAPER_TABLE_I['v_px'][k]}"]
            for c in cases:
                segs = results[c.label].summary.get("segments", [])
                seg = next((s for s in segs if s["segment"] == k), None)
                if seg is None:
                    row.append("—")
                    continue
                lu, lv = seg["left_narrow"]["u_px"], seg["left_narrow"]["v_px"]
                ru, rv = seg["right_narrow"]["u_px"], seg["right_narrow"]["v_px"]
                row.append(f"L ({lu:.1f}, {lv:.1f}) R ({ru:.1f}, {rv:.1f})")
            rows.append(row)
        header = ["distance [cm]", "paper (u, v)", *[f"{c.label}" for c in cases]]
        worst = {c.label: _narrow_max(results[c.label].summary) for c in cases}
        self.sections.append(
            "## Distance sweep (Table I)\n\nTarget straight ahead of the eyes; its position in "
            "the narrow images after settling (image centre (320, 240)). The paper measured "
            "up to 19 px off centre.\n\n" + md_table(header, rows) + "\n\nLargest steady-state "
            "narrow-image error per case [px]: "
            + ", ".join(f"{k} {v:.2f}" for k, v in worst.items()) + "\n")

    def nodding(self) -> None:
        cases = [Case("pinv, disturbance", "pinv", ["tasks.nodding.mode=disturbance"]),
                 Case("pinv, null space", "pinv", ["tasks.nodding.mode=secondary"]),
                 Case("qp, disturbance", "qp", ["tasks.nodding.mode=disturbance"]),
                 Case("qp, soft secondary", "qp", ["tasks.nodding.mode=secondary"]),
                 Case("qp, strict secondary", "qp", ["tasks.nodding.mode=secondary",
                                                     "controller.qp.priority=strict"]),
                 Case("placo, secondary", "placo", ["tasks.nodding.mode=secondary"])]
        extra = self._quick([], ["run.duration_s=2.5", "run.settle_s=1"])
        res = {c.label: self._run("nodding", c, "nodding.yaml", extra) for c in cases}
        figs = self.out / "figures"
        runs = {k: (r.log, r.system.model) for k, r in res.items()}
        pixel_figure({k: v for k, v in runs.items() if k.startswith("pinv")},
                     figs / "nodding_pinv_pixels.png", "Nodding, pseudoinverse: disturbance vs "
                     "null space (paper Figs 6–7)")
        pixel_figure({k: v for k, v in runs.items() if k.startswith("qp")},
                     figs / "nodding_qp_pixels.png", "Nodding, QP: disturbance vs secondary")
        joints_figure(runs, figs / "nodding_joints.png", "Neck pitch and the joints that "
                      "compensate it (paper Fig 5)", ("neck_pitch", "head_pitch", "eye_tilt"))
        rows = [[k, r.summary["pixel_error"]["left_narrow"]["max_px"],
                 r.summary["pixel_error"]["left_narrow"]["rms_px"],
                 r.summary["pixel_error"]["left_wide"]["max_px"],
                 r.summary["limit_violations"]] for k, r in res.items()]
        self.sections.append(
            "## Nodding (III-B, Figs 5–7)\n\nThe neck pitch follows 0.3 rad · sin(2π·0.5 Hz·t), "
            "either applied to the joint behind the controller's back (disturbance) or given to "
            "it as a lower-priority task.\n\n"
            + md_table(["case", "max narrow err [px]", "RMS narrow [px]", "max wide err [px]",
                        "limit violations"], rows)
            + "\n\n![pinv](figures/nodding_pinv_pixels.png)\n![qp](figures/nodding_qp_pixels.png)"
            "\n![joints](figures/nodding_joints.png)\n")

    def joint_limits(self) -> None:
        cases = [Case("pinv, no limit handling", "pinv", ["tasks.joint_limits.enabled=false"]),
                 Case("pinv, null-space retreat", "pinv", ["tasks.joint_limits.enabled=true"]),
                 Case("qp, hard limits", "qp", ["tasks.joint_limits.enabled=false"])]
        extra = self._quick([], ["run.duration_s=4", "run.settle_s=1"])
        res = {c.label: self._run("joint_limits", c, "joint_limits.yaml", extra)
               for c in cases}
        figs = self.out / "figures"
        runs = {k: (r.log, r.system.model) for k, r in res.items()}
        pixel_figure(runs, figs / "joint_limits_pixels.png", "Target in the images, head-pitch "
                     "limit 0.2 rad (paper Fig 9)")
        joints_figure(runs, figs / "joint_limits_joints.png", "The most significant joints "
                      "against their limits (paper Figs 10–11)",
                      ("head_pitch", "neck_pitch", "eye_tilt"))
        rows = [[k, r.summary["pixel_error"]["left_narrow"]["max_px"],
                 r.summary["limit_violations"], r.summary["min_limit_margin_rad"],
                 r.summary["min_limit_margin_joint"]] for k, r in res.items()]
        self.sections.append(
            "## Joint limits (III-C, Figs 9–11)\n\nThe target moves ±1000 mm up and down "
            "1000 mm in front of the head; the head-pitch limit is 0.2 rad.\n\n"
            + md_table(["case", "max narrow err [px]", "limit violations", "min margin [rad]",
                        "joint"], rows)
            + "\n\n![pixels](figures/joint_limits_pixels.png)\n"
            "![joints](figures/joint_limits_joints.png)\n")

    FAR_DISTANCES_M = (10.0, 15.0, 30.0, 100.0)
    FAR_DIRECTIONS: ClassVar[dict[str, tuple[float, float, float]]] = {
        "straight": (1.0, 0.0, 0.0), "off-axis": (1.0, 0.3, 0.1)}
    FAR_EYES_M = (0.095, 0.0, 1.62)  # between the narrow cameras at rest

    def far_targets(self) -> None:
        """Targets beyond the virtual links' reach (10 m), perfect model: the exact target in
        every mode in the kinematic loop (as issue 19 measured them), qp with the projected wide
        stereo, and qp in the MuJoCo closed loop."""
        eyes = np.array(self.FAR_EYES_M)
        targets = [(d, label, eyes + d * np.asarray(v) / v[0])
                   for d in self.FAR_DISTANCES_M for label, v in self.FAR_DIRECTIONS.items()]
        dwell = 3.0  # MuJoCo's servos and the posture task's 1 s drift: ≈ 0.08 px after 2 s
        points = "[" + ",".join(f"[{x:.6f},{y:.6f},{z:.6f}]" for _, _, (x, y, z) in targets) + "]"
        extra = ["scenario.kind=steps", f"scenario.points_m={points}", f"scenario.dwell_s={dwell}",
                 f"run.duration_s={dwell * len(targets)}", f"run.settle_s={dwell - 0.5}"]
        truth = ["sim.kind=kinematic", "perception.mode=truth"]
        cases = [Case("qp", "qp", truth), Case("qp strict", "qp", [
            *truth, "controller.qp.priority=strict"]), Case("pinv", "pinv", truth),
            Case("placo", "placo", truth),
            Case("qp, projected perception", "qp", ["sim.kind=kinematic",
                                                    "perception.mode=projected"]),
            Case("qp, MuJoCo", "qp", ["perception.mode=truth"])]
        worst: dict[str, list[float]] = {}
        for c in cases:
            res = self._run("far_targets", c, "default.yaml", extra)
            log, model = res.log, res.system.model
            uv = np.asarray(log.uv)
            seg, ss = np.asarray(log.segment), steady_mask(log, res.summary["settle_s"])
            narrow = [log.cameras.index(e.narrow) for e in model.eyes]
            err = np.hypot(uv[:, narrow, 0] - 320.0, uv[:, narrow, 1] - 240.0).max(axis=1)
            worst[c.label] = [float(np.max(err[(seg == k) & ss])) for k in range(len(targets))]
        self.summary["far_targets_worst_narrow_px"] = {
            "targets_m": [[float(x) for x in r] for _, _, r in targets], **worst}
        rows = [[d, label, *(worst[c.label][k] for c in cases)]
                for k, (d, label, _) in enumerate(targets)]
        top = max(max(v) for v in worst.values())
        self.sections.append(
            "## Far targets\n\nThe target beyond the virtual links' reach (10 m), straight ahead "
            "or off-axis (0.3 to the side and 0.1 up per metre), held "
            f"{dwell:g} s each; worst narrow-image error [px] from {dwell - 0.5:g} s after each "
            "step; perfect model, the exact target in the kinematic loop — but for the column "
            "triangulated by the wide pair (whose depth at 100 m is not known: the gaze needs "
            "only the direction) and the MuJoCo closed loop's (servos, physics at 500 Hz). "
            "Each eye's target is pulled back along its own line of sight "
            "into the links' reach (`qp_gaze/tasks/gaze.py`); before, the links saturated at "
            "10 m and the narrow images were 2.5–5.8 px off (qp, placo), pinv lost the target."
            "\n\n" + md_table(["distance [m]", "direction", *[c.label for c in cases]], rows)
            + f"\n\nWorst over all: {top:.3f} px (target ≤ 0.1 px).\n")

    KINDS: ClassVar[dict[str, list[str]]] = {
        "all: links ±3 mm, joint zeros ±1°, camera mounts ±1°": [
            "model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
            "model_errors.camera_mount_deg=1"],
        "links ±3 mm": ["model_errors.link_offset_mm=3"],
        "joint zeros ±1°": ["model_errors.joint_offset_deg=1"],
        "camera mounts ±1°": ["model_errors.camera_mount_deg=1"],
        "focal ±2 %, principal points ±5 px": ["model_errors.focal_pct=2",
                                                "model_errors.principal_px=5"],
    }

    def _heads(self, kind: str) -> int:
        first = kind == next(iter(self.KINDS))
        return (2 if first else 1) if self.quick else (100 if first else 20)

    # the model-error study's perception sources: overrides on top of the study's
    MODEL_ERROR_SOURCES: ClassVar[dict[str, list[str]]] = {
        "wide stereo (projected)": [], "true position": ["perception.mode=truth"],
        "foveal (projected)": ["perception.foveal=true"]}

    def model_errors(self) -> None:
        base = ["perception.mode=projected", "perception.pixel_noise_px=0.0",
                "scenario.dwell_s=1.5", "run.duration_s=7.5", "run.settle_s=1.0"]
        if self.quick:
            base += ["scenario.dwell_s=1.2", "run.duration_s=6.0"]
        sources = self.MODEL_ERROR_SOURCES
        runs = [(kind, src, seed, *prepare(TASKS / "distance_sweep.yaml",
                                           [*CLOSED_LOOP, *base, *errors, *more,
                                            f"model_errors.seed={seed}"], mode="qp"))
                for kind, errors in self.KINDS.items() for seed in range(self._heads(kind))
                for src, more in sources.items()]
        errs: dict[str, dict[str, list[float]]] = {
            kind: {src: [] for src in sources} for kind in self.KINDS}
        vergence: dict[str, list[float]] = {k: [] for k in self.KINDS}  # right − left [deg]
        model = build_model(runs[0][4])  # every head's controller model is the nominal one
        geometry = _parallax_geometry(model)
        for (kind, src, _, _, cfg), res in zip(
                runs, self._run_points([p for *_, p, _ in runs]), strict=True):
            errs[kind][src].append(_narrow_max(res.summary))
            if src == next(iter(sources)):
                vergence[kind].append(_vergence_error_deg(cfg, model))

        def stats(v: list[float]) -> dict[str, float]:
            return {"median_px": float(np.nanmedian(v)), "p95_px": float(np.nanpercentile(v, 95)),
                    "max_px": float(np.nanmax(v)), "heads": len(v)}

        table = {k: {src: stats(v) for src, v in d.items()} for k, d in errs.items()}
        self.summary["model_errors"] = {"stats": table, "per_head_max_px": errs,
                                        "per_head_vergence_error_deg": vergence}
        first = next(iter(self.KINDS))
        histogram_figure({src: np.asarray(v) for src, v in errs[first].items()},
                         self.out / "figures" / "model_errors.png",
                         f"{len(errs[first][next(iter(sources))])} perturbed heads ({first}): "
                         "worst narrow error per sweep",
                         "max narrow-image error over the distance sweep [px]")
        rows = [[k, src, st["heads"], st["median_px"], st["p95_px"], st["max_px"]]
                for k, d in table.items() for src, st in d.items()]
        self.sections.append(
            "## Model errors\n\nThe simulated head differs from the controller's model; the "
            "target is triangulated from the wide cameras *through the same wrong model* (the "
            "paper's set-up), or — for contrast — given to the controller exactly, or "
            "triangulated by the narrow pair once both narrow cameras see it (foveal "
            "perception, `perception.foveal`: not in the paper). Each head "
            "runs the distance sweep (30–400 cm); the figure is its worst steady-state "
            "narrow-image error.\n\n"
            + md_table(["perturbation", "target from", "heads", "median [px]", "95th pct [px]",
                        "max [px]"], rows) + "\n\n![errors](figures/model_errors.png)\n"
            + self._vergence_table(errs, vergence, geometry))

    def _vergence_table(self, errs: dict, vergence: dict, geometry: tuple | None) -> str:
        """Joint zeros only: each head's eye-pan vergence error Δ against its worst narrow error
        and the parallax floor f_n·(h/B)·|Δ| (README, model errors)."""
        kind = "joint zeros ±1°"
        if kind not in errs or geometry is None:
            return ""
        f_n, h, base = geometry
        worst = errs[kind]["wide stereo (projected)"]
        foveal = errs[kind].get("foveal (projected)", [np.nan] * len(worst))
        order = sorted(range(len(worst)), key=lambda i: abs(vergence[kind][i]))
        rows = [[i, vergence[kind][i], f_n * h / base * np.radians(abs(vergence[kind][i])),
                 worst[i], foveal[i]] for i in order]
        return (
            f"\n**Joint zeros ±1°, per head.** Only the eye pans' zero errors differ between the "
            "eyes (neck and eye tilt move all four cameras rigidly, and cancel); their difference "
            "Δ is a vergence error. The wide pair then measures the inverse depth off by Δ/B "
            f"(B = {base * 1e3:.0f} mm) at any distance, and the narrow camera, h = "
            f"{h * 1e3:.0f} mm below its wide one, corrects its parallax with that depth: it lands "
            f"f_n·(h/B)·|Δ| off (f_n = {f_n:.0f} px), vertically, wherever the target is. "
            "Foveal perception aims each narrow camera along its own measured ray instead.\n\n"
            + md_table(["head", "Δ = right − left pan zero [°]", "f_n·(h/B)·|Δ| [px]",
                        "worst narrow [px]", "foveal: worst narrow [px]"], rows) + "\n")

    CALIBRATED_HEADS = 100
    RENDERED_HEADS = 10

    def calibration(self) -> None:
        """The model-error study's heads (all five errors) before and after their own
        calibration, with a perfect calibration as the floor; the first RENDERED_HEADS also
        through the rendered closed loop."""
        args = [(seed, self.out / "calibrations", 8 if self.quick else 20, self.quick,
                 seed < self.n_rendered, 0) for seed in range(self.n_heads)]
        # a rendered head's closed loop has a render worker: two cores
        jobs = [Job(str(a[0]), _calibrated_head_job, (a,), cores=2 if a[4] else 1)
                for a in args]
        heads = self._run_jobs(jobs, "heads", lambda k: f"seed {k}")
        self.summary["calibration"] = {"heads": heads, "stats": self._calibration_stats(heads)}
        self.sections.append(self._calibration_section(heads))

    @staticmethod
    def _calibration_stats(heads: list[dict[str, Any]]) -> dict[str, Any]:
        def stats(v: list[float]) -> dict[str, float]:
            a = np.asarray(v, float)
            return {"median": float(np.nanmedian(a)), "p95": float(np.nanpercentile(a, 95)),
                    "max": float(np.nanmax(a)), "n": int(np.sum(np.isfinite(a)))}

        labels = [k for k in ("uncalibrated", "calibrated", "perfect", "rendered uncalibrated",
                              "rendered calibrated") if any(k in h["narrow_max_px"] for h in heads)]
        out = {"narrow_max_px": {k: stats([h["narrow_max_px"].get(k, np.nan) for h in heads])
                                 for k in labels}}
        # what the calibration leaves beyond the head's own floor (its vertical disparity)
        out["calibrated_minus_perfect_px"] = stats(
            [h["narrow_max_px"]["calibrated"] - h["narrow_max_px"]["perfect"] for h in heads])
        floor = [h.get("floor_px", np.nan) for h in heads]
        out["floor_px"] = stats(floor)
        out["calibrated_minus_floor_px"] = stats(
            [h["narrow_max_px"]["calibrated"] - f for h, f in zip(heads, floor, strict=True)])
        out["calibration"] = {k: stats([h["calibration"][k] for h in heads])
                              for k in heads[0]["calibration"]}
        return out

    def _calibration_section(self, heads: list[dict[str, Any]]) -> str:
        st = self._calibration_stats(heads)
        poses = 8 if self.quick else 20
        series = {k: np.array([h["narrow_max_px"][k] for h in heads])
                  for k in ("uncalibrated", "calibrated", "perfect")}
        histogram_figure(series, self.out / "figures" / "calibration.png",
                         f"{len(heads)} heads (links ±3 mm, joint zeros ±1°, mounts ±1°, "
                         "focal ±2 %, principal points ±5 px)",
                         "max narrow-image error over the distance sweep [px]")
        rows = [[k, v["n"], f"{v['median']:.2f}", f"{v['p95']:.2f}", f"{v['max']:.2f}"]
                for k, v in [*st["narrow_max_px"].items(),
                             ("floor: half the vertical disparity, f_y·tan(|Δ|/2)",
                              st["floor_px"]),
                             ("calibrated − perfect", st["calibrated_minus_perfect_px"]),
                             ("calibrated − floor", st["calibrated_minus_floor_px"])]]
        names = {"seconds": "time per head [s]", "rms_px": "reprojection RMS, worst camera [px]",
                 "focal_pct": "focal length error [%]",
                 "principal_narrow_px": "principal point error, narrow [px]",
                 "principal_wide_px": "principal point error, wide [px]",
                 "wide_narrow_rotation_deg": "wide→narrow rotation error [deg]",
                 "wide_narrow_across_mm": "wide→narrow translation error across [mm]",
                 "wide_narrow_along_mm": "wide→narrow translation error along [mm]",
                 "mapping_max_px": "wide→narrow mapping error, 0.3 m–∞, whole image [px]",
                 "mapping_centre_px": "wide→narrow mapping error, 0.3 m–∞, image centre [px]",
                 "relative_rotation_deg": "any two cameras' relative rotation error [deg]",
                 "identified_zero_error_deg": "joint zeros the images determine: error [deg]"}
        crow = [[names.get(k, k), f"{v['median']:.3f}", f"{v['p95']:.3f}", f"{v['max']:.3f}"]
                for k, v in st["calibration"].items()]
        return (
            "## Calibration\n\nEach head of the model-error study, with intrinsics errors as "
            f"well, calibrated from its own rendered chessboards (`qp-gaze calibrate`: {poses} "
            "views per stage and eye), then run through the distance sweep without its "
            "calibration, with it, and with a *perfect* one (its true errors — the best any "
            "calibration can do; what remains is the head's vertical disparity, which no "
            "joint of a common-tilt head can remove: the eyes share it). The *floor* row is "
            "that disparity computed from each true head, no simulation: half the "
            "difference between the angles the two narrow centre rays make with the pan "
            "axes and the angles the sweep's points need from the two cameras, f_y·tan(|Δ|/2) "
            "at the worst point (`disparity_floor_px`). Projected "
            "perception, no pixel noise, unless marked rendered (the paper's set-up end to "
            "end).\n\n"
            + md_table(["worst narrow error over the sweep", "heads", "median [px]",
                        "95th pct [px]", "max [px]"], rows)
            + "\n\n![calibration](figures/calibration.png)\n\nThe calibrations, per head "
            "(worst over the cameras or eyes of a head; median, 95th percentile and max over "
            "heads):\n\n" + md_table(["", "median", "95th pct", "max"], crow) + "\n")

    def saccades(self) -> None:
        extra = self._quick([], ["scenario.dwell_s=1.6", "run.duration_s=8.0"])
        case = Case("qp", "qp")
        res = self._run("saccades", case, "saccades.yaml", extra)
        sacs = [s for s in res.summary.get("saccades", []) if s["amplitude_deg"] >= 1.0]
        figs = self.out / "figures"
        main_sequence_figure({"qp, MuJoCo": sacs}, figs / "saccades_main_sequence.png")
        windows = {f"{s['amplitude_deg']:.0f}° shift": (s["t_onset"], s["t_onset"] + 1.5)
                   for s in sacs if s["amplitude_deg"] > 15}
        if windows:
            eye_neck_figure(res.log, res.system.model, windows, figs / "saccades_traces.png")

        def f(x, scale=1.0):
            return float("nan") if x is None else scale * x

        rows = [[s["amplitude_deg"], 1e3 * s["duration_s"], s["peak_eye_speed_deg_s"],
                 f(s["foveated_s"], 1e3), f(s["overshoot_frac"], 100), s["zero_crossings"],
                 f(s.get("eye_share"), 100), f(s.get("neck_share"), 100)] for s in sacs]
        lo, hi = HUMAN_PEAK_DEG_S
        self.sections.append(
            "## Saccades and eye–head coordination\n\n`tasks/saccades.yaml`: the target jumps "
            "5°, 10°, 20°, 40° (seen from the eyes); the eyes make each shift on a minimum-jerk "
            "path, then the neck takes it over. Humans: peak speed "
            f"{lo:.0f}–{hi:.0f}°/s for 20–40°, duration ≈ 21 ms + 2.2 ms/° (20–200 ms); this "
            "head's eyes are limited to 6 rad/s (344°/s), so the larger saccades are "
            "speed-limited (at most 90 % of it).\n\n"
            + md_table(["amplitude [°]", "duration [ms]", "peak eye speed [°/s]",
                        "≤ 5 px after [ms]", "overshoot [%]", "zero crossings",
                        "eyes' share at foveation [%]", "neck's share 1 s later [%]"], rows)
            + "\n\n![main sequence](figures/saccades_main_sequence.png)\n"
            + ("![traces](figures/saccades_traces.png)\n" if windows else ""))

    LATENCIES_MS = (0, 5, 10, 15, 20, 50, 100, 150, 200)  # --quick: (0, 20, 200)
    GYRO_NOISE = (0.0, 0.005, 0.01, 0.02)  # --quick: (0, 0.01)

    def moving_base(self) -> None:
        """A head on a moving body (issue 16): the walking preset and a base yaw ±10° at 1 Hz,
        VOR on and off, stabilisation without vision, IMU latency and noise sweeps."""
        quick = self.quick
        latencies = (0, 20, 200) if quick else self.LATENCIES_MS
        gyro_noise = (0.0, 0.01) if quick else self.GYRO_NOISE
        walk_extra = self._quick([], ["run.duration_s=1.5", "run.settle_s=0.5"])
        walk = [Case("VOR", "qp"), Case("visual loop alone", "qp", ["tasks.vor.enabled=false"]),
                Case("rotational VOR only", "qp", ["tasks.vor.translation=false"]),
                Case("servos without the acceleration compensation", "qp",
                     ["base_motion.compensate_acceleration=false"])]
        res = {c.label: self._run("moving_base_walking", c, "walking.yaml", walk_extra,
                                  render=c.label == "VOR") for c in walk}
        T = 1.5 if quick else 10.0  # the stabilisation: after settling, the IMU alone for T
        stab = Case("stabilised, IMU alone", "qp", [
            "perception.mode=truth", f"run.duration_s={1.0 + T}", "run.settle_s=1.0",
            "scenario.commands=[{t_s: 1.0, stabilise: true}]"])
        stab_noisy = Case("stabilised, gyro σ 0.005 rad/s, bias 0.5 mrad/s per axis", "qp",
                          [*stab.overrides, "imu.gyro_noise_rad_s=0.005",
                           "imu.velocity_noise_m_s=0.002",
                           "imu.gyro_bias_rad_s=[0.0005,0.0005,0.0005]"])
        for c in (stab, stab_noisy):
            res[c.label] = self._run("moving_base_walking", c, "walking.yaml", [])
        yaw_extra = self._quick(["perception.mode=projected"],
                                ["perception.mode=projected", "run.duration_s=1.5",
                                 "run.settle_s=0.5"])
        off = self._run("moving_base_yaw", Case("visual loop alone", "qp",
                                                ["tasks.vor.enabled=false"]),
                        "base_yaw.yaml", yaw_extra)
        lat = [self._run("moving_base_yaw", Case(f"VOR, latency {ms} ms", "qp",
                                                 [f"imu.latency_s={ms / 1000}"]),
                         "base_yaw.yaml", yaw_extra) for ms in latencies]
        comp = [self._run("moving_base_yaw", Case(f"VOR, latency {ms} ms compensated", "qp",
                                                  [f"imu.latency_s={ms / 1000}",
                                                   "imu.compensate_latency=true"]),
                          "base_yaw.yaml", yaw_extra) for ms in latencies]
        noise = [self._run("moving_base_yaw", Case(f"VOR, gyro σ {s} rad/s", "qp",
                                                   [f"imu.gyro_noise_rad_s={s}"]),
                           "base_yaw.yaml", yaw_extra) for s in gyro_noise]

        def narrow(r: Result) -> dict[str, Any]:
            return r.summary["pixel_error"]["left_narrow"]

        f = self.out / "figures"
        off_px = narrow(off)["max_px"]
        lat_px = [narrow(r)["max_px"] for r in lat]
        comp_px = [narrow(r)["max_px"] for r in comp]
        sweep_figure(list(latencies), {"VOR": lat_px, "VOR, latency compensated": comp_px},
                     {"visual loop alone": off_px},
                     f / "moving_base_latency.png", "Base yaw ±10° at 1 Hz: narrow error "
                     "against the IMU's latency", "IMU latency [ms]", "max narrow error [px]")
        sweep_figure(list(gyro_noise), {"VOR": [narrow(r)["slip_rms_px_s"] for r in noise]},
                     {}, f / "moving_base_noise.png", "Base yaw: retinal slip against the "
                     "gyro's noise", "gyro σ per reading [rad/s]", "retinal slip RMS [px/s]")
        pixel_figure({k: (res[k].log, res[k].system.model) for k in ("VOR", "visual loop alone")},
                     f / "moving_base_walking.png", "Walking preset: the target in the images",
                     ("left_narrow",))
        stops = vor_stops_helping_ms(list(latencies), lat_px, off_px)
        stops_comp = vor_stops_helping_ms(list(latencies), comp_px, off_px)
        self.summary["moving_base_vor_stops_helping_ms"] = {"raw": stops,
                                                            "compensated": stops_comp}

        def row(label: str, r: Result) -> list[Any]:
            n = narrow(r)
            fx = r.system.model.cameras["left_narrow"].fx
            return [label, n["max_px"], n["rms_px"], n["slip_rms_px_s"],
                    math.degrees(math.atan(n["max_px"] / fx))]

        rows = [row(f"walking, {k}", r) for k, r in res.items()]
        rows += [row("base yaw, visual loop alone", off)]
        rows += [row(f"base yaw, {c}", r) for c, r in
                 zip([f"VOR, latency {ms} ms" for ms in latencies], lat, strict=True)]
        rows += [row(f"base yaw, {c}", r) for c, r in
                 zip([f"VOR, latency {ms} ms, compensated" for ms in latencies], comp,
                     strict=True)]
        rows += [row(f"base yaw, VOR, gyro σ {s} rad/s", r)
                 for s, r in zip(gyro_noise, noise, strict=True)]
        def at(ms: float | None) -> str:
            return (f"at {ms:.0f} ms (interpolated)" if ms is not None
                    else f"beyond {latencies[-1]} ms")

        where = ("the VOR stops helping (its max error reaches the visual loop's alone, "
                 f"{off_px:.0f} px) {at(stops)} of IMU latency; with the latency compensated "
                 f"(`imu.compensate_latency`) {at(stops_comp)}")
        self.sections.append(
            "## A head on a moving body (IMU, VOR, stabilisation)\n\n`tasks/walking.yaml` "
            "(the walking preset under the head, a static target 1.5 m ahead; "
            + ("the VOR case rendered, the others projected" if quick else "rendered")
            + "; the "
            "stabilisation: true target until the `stabilise` command at 1 s, then "
            f"{T:g} s of the IMU alone) and `tasks/base_yaw.yaml` (±10° at 1 Hz, projected "
            "perception) for the sweeps. Narrow camera `left_narrow`; gaze [°] = the max "
            "error's angle off the optical axis.\n\n"
            + md_table(["case", "max narrow err [px]", "RMS narrow [px]",
                        "retinal slip RMS [px/s]", "max gaze err [°]"], rows)
            + f"\n\nIMU latency sweep: {where}.\n\n"
            "![latency](figures/moving_base_latency.png)\n"
            "![noise](figures/moving_base_noise.png)\n"
            "![walking](figures/moving_base_walking.png)\n")

    # ------------------------------------------------------------------ all

    @classmethod
    def _study_size(cls, quick: bool, heads: int | None, rendered: int | None
                    ) -> tuple[int, int]:
        n = heads if heads is not None else 1 if quick else cls.CALIBRATED_HEADS
        m = rendered if rendered is not None else min(n, 1 if quick else cls.RENDERED_HEADS)
        return n, m

    def args(self) -> list[str]:
        """The command-line options that make this report (``--out`` aside)."""
        a = ["--quick"] if self.quick else []
        if self.only != list(EXPERIMENTS):
            a += ["--only", *self.only]
        if "calibration" in self.only:
            if self.n_heads != self._study_size(self.quick, None, None)[0]:
                a += ["--heads", str(self.n_heads)]
            if self.n_rendered != self._study_size(self.quick, self.n_heads, None)[1]:
                a += ["--rendered-heads", str(self.n_rendered)]
        return a

    def run(self) -> dict[str, Any]:
        from tqdm import tqdm

        runs = {"distance_sweep": 4, "nodding": 6, "joint_limits": 3,
                "far_targets": 6, "saccades": 1,
                "moving_base": 7 + (8 if self.quick else 2 * len(self.LATENCIES_MS)
                                    + len(self.GYRO_NOISE)),
                "model_errors": len(self.MODEL_ERROR_SOURCES)
                * sum(self._heads(k) for k in self.KINDS),
                "calibration": self.n_heads}
        total = sum(runs[k] for k in self.only)
        self._bar = tqdm(total=total, unit="run", desc="compare", disable=not self.progress)
        try:
            for name in EXPERIMENTS:
                if name in self.only:
                    getattr(self, name)()
        finally:
            self._bar.close()
            self._bar = None
            self.engine.close()
        head = ("# qp_gaze — the paper's experiments\n\nMade by `qp-gaze compare"
                + "".join(f" {a}" for a in self.args()) + "`: MuJoCo closed loop, "
                + ("projected (one distance-sweep case rendered)" if self.quick else "rendered")
                + " wide-stereo perception unless stated, control 100 Hz, vision 60 Hz.\n")
        write_atomic(self.out / "report.md", head + "\n" + "\n".join(self.sections))
        write_atomic(self.out / "summary.json", json.dumps(self.summary, indent=1,
                                                           default=float) + "\n")
        return self.summary
