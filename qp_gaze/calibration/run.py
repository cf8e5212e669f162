"""``qp-gaze calibrate``: take the pictures (or read them), detect, solve, write.

    qp-gaze calibrate TASKS.yaml [--set key=value …] [--poses N] [--images DIR]
                      [--save-images DIR] --out DIR

Without ``--images`` the *simulated* head is calibrated — the task file's ``model_errors``
apply, so it is the perturbed head that takes the pictures — and the summary compares every
estimate with the truth. With ``--images DIR`` a real head's pictures are read
(:mod:`~.dataset`). Either way the controller's *nominal* model is the start (a task file's own
``calibration:`` is ignored: a calibration corrects the robot file, not another calibration).

Writes, only once everything has succeeded (each file under a temporary name, then renamed):
``DIR/calibration.yaml`` (:mod:`~.apply`), ``DIR/summary.json`` (RMS per camera, views used
and rejected with the reasons, the fit's σ of every parameter, timings, the truth),
``DIR/report.md`` with ``DIR/figures/``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qp_gaze.calibration import dataset
from qp_gaze.calibration.board import DEFAULT_BOARD, Board
from qp_gaze.calibration.capture import Plan, Shot, SimRig, plan
from qp_gaze.calibration.detect import SUBPIX_MIN_SQUARE_PX, Corners, detect, to_gray
from qp_gaze.calibration.geometry import compose, invert
from qp_gaze.calibration.solve import STAND, ShotInfo, Solution, solve
from qp_gaze.camera import PinholeCamera
from qp_gaze.config import Config, load_config
from qp_gaze.errors import CalibrationError, ConfigError
from qp_gaze.model import HeadModel

WIDE_FOV_RAD = math.radians(40.0)  # cameras wider than this get cornerSubPix on large squares


@dataclass
class Options:
    """``poses``: views per stage and eye (see :mod:`~.capture`); ``workers``: corner
    detection processes (0: in this process; None: one per core, at most 2 — spawned, so a
    script calling :func:`calibrate` with workers needs ``if __name__ == "__main__":``);
    ``seed``: the plan's; ``prior_mm``, ``prior_deg``: the fit's priors (:mod:`~.kinematic`)."""

    poses: int = 20
    workers: int | None = 0
    seed: int = 0
    prior_mm: float = 5.0
    prior_deg: float = 2.0
    save_images: Path | None = None
    progress: bool = True
    board: Board = field(default_factory=lambda: DEFAULT_BOARD)


@dataclass
class Outcome:
    calibration_path: Path
    summary: dict[str, Any]
    solution: Solution


# --------------------------------------------------------------------------- detection

def _init_worker() -> None:
    import cv2

    cv2.setNumThreads(1)


def _detect_job(gray: np.ndarray, board: Board, refine: float | None,
                roi: tuple[int, int, int, int] | None) -> Corners | None:
    return detect(gray, board, refine, roi)


class Detector:
    """Corner detection, in worker processes (the renders or file reads go on meanwhile) or
    here; results are collected by key."""

    def __init__(self, board: Board, workers: int | None) -> None:
        self.board = board
        if workers is None:
            workers = min(2, os.cpu_count() or 1)
        self.pool = (cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(
            "spawn"), initializer=_init_worker) if workers > 0 else None)
        self.jobs: dict[Hashable, Any] = {}

    def submit(self, key: Hashable, gray: np.ndarray, refine: float | None,
               roi: tuple[int, int, int, int] | None = None) -> None:
        if self.pool is None:
            self.jobs[key] = detect(gray, self.board, refine, roi)
        else:
            self.jobs[key] = self.pool.submit(_detect_job, gray, self.board, refine, roi)

    def results(self) -> dict[Hashable, Corners | None]:
        out = {k: (j.result() if isinstance(j, cf.Future) else j) for k, j in self.jobs.items()}
        self.close()
        return out

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
            self.pool = None


def _refine(cam: PinholeCamera) -> float | None:
    return SUBPIX_MIN_SQUARE_PX if cam.hfov_rad > WIDE_FOV_RAD else None


def _roi(model: HeadModel, shot: Shot, camera: str, board: Board
         ) -> tuple[int, int, int, int] | None:
    """Where the nominal model expects the card in the image, with room for ±2° of error."""
    if shot.board_pose is None:
        return None
    model.update(np.concatenate([shot.q, model.rest[model.n_joints:]]))
    cam = model.cameras[camera]
    T_cb = compose(invert(model.camera_pose(camera)), shot.board_pose)
    w, h = board.size_m
    pts = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0],
                    [-w / 2, h / 2, 0]]) @ T_cb[0].T + T_cb[1]
    if np.any(pts[:, 2] <= 0):
        return None
    u = cam.fx * pts[:, 0] / pts[:, 2] + cam.cx
    v = cam.fy * pts[:, 1] / pts[:, 2] + cam.cy
    m = cam.fx * math.tan(math.radians(2.0)) + 0.15 * max(np.ptp(u), np.ptp(v))
    return (int(u.min() - m), int(v.min() - m), math.ceil(u.max() + m),
            math.ceil(v.max() + m))


# --------------------------------------------------------------------------- the two sources

@dataclass
class Captured:
    shots: dict[Hashable, ShotInfo]
    views: dict[tuple[Hashable, str], Corners]
    missed: dict[tuple[Hashable, str], str]
    examples: dict[str, tuple[np.ndarray, Corners]]  # camera → a grey image and its corners
    timings_s: dict[str, float]
    n_images: int


def _progress(enabled: bool, total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="img", desc=desc, disable=not enabled, leave=False)


def capture_sim(sim: Any, model: HeadModel, the_plan: Plan, opts: Options) -> Captured:
    """Render every shot of the plan with the simulated head and detect its corners."""
    rig = SimRig(sim)
    board = opts.board
    det = Detector(board, opts.workers)
    shots: dict[Hashable, ShotInfo] = {}
    grays: dict[tuple[Hashable, str], np.ndarray] = {}
    n_img = sum(len(s.cameras) for s in the_plan.shots)
    bar = _progress(opts.progress, n_img, "calibrate: render + detect")
    t0 = time.perf_counter()
    try:
        for shot in the_plan.shots:
            key = (shot.stage, shot.index)
            shots[key] = ShotInfo(shot.stage, shot.q.copy())
            images = rig.images(shot)
            for cam, img in images.items():
                gray = to_gray(img)
                if opts.save_images is not None:
                    dataset.save_image(opts.save_images, shot.stage, shot.index, cam, img)
                if sum(1 for (_, c) in grays if c == cam) < 3:
                    grays[(key, cam)] = gray
                det.submit((key, cam), gray, _refine(model.cameras[cam]),
                           _roi(model, shot, cam, board))
                bar.update()
        sim.set_board(None)
        found = det.results()
    finally:
        det.close()
        bar.close()
    if opts.save_images is not None:
        for stage in ("board", "head"):
            dataset.write_joints(opts.save_images, stage, model.joint_names,
                                 {k[1]: s.q for k, s in shots.items() if k[0] == stage})
    return _collect(shots, found, grays, time.perf_counter() - t0, n_img)


def capture_images(root: Path, model: HeadModel, opts: Options) -> Captured:
    """Read a folder of pictures (:mod:`~.dataset`) and detect their corners."""
    files = dataset.scan(root, list(model.cameras))
    n = model.n_joints
    shots: dict[Hashable, ShotInfo] = {}
    for stage in ("board", "head"):
        numbers = {f.shot for f in files if f.stage == stage}
        if not numbers:
            continue
        q = dataset.read_joints(root / stage / "joints.csv", model.joint_names, numbers,
                                required=stage == "head")
        for k in numbers:
            shots[(stage, k)] = ShotInfo(stage, q.get(k, model.rest[:n]).copy())
    sizes = {c: (k.width, k.height) for c, k in model.cameras.items()}
    det = Detector(opts.board, opts.workers)
    grays: dict[tuple[Hashable, str], np.ndarray] = {}
    bar = _progress(opts.progress, len(files), "calibrate: read + detect")
    t0 = time.perf_counter()
    try:
        for f, gray in dataset.iter_images(files, sizes):
            key = (f.stage, f.shot)
            if sum(1 for (_, c) in grays if c == f.camera) < 3:
                grays[(key, f.camera)] = gray
            det.submit((key, f.camera), gray, _refine(model.cameras[f.camera]))
            bar.update()
        found = det.results()
    finally:
        det.close()
        bar.close()
    return _collect(shots, found, grays, time.perf_counter() - t0, len(files))


def _collect(shots: dict[Hashable, ShotInfo], found: dict[Hashable, Corners | None],
             grays: dict[tuple[Hashable, str], np.ndarray], seconds: float, n_img: int
             ) -> Captured:
    views = {k: v for k, v in found.items() if v is not None}
    missed = {k: "board not found" for k, v in found.items() if v is None}
    examples: dict[str, tuple[np.ndarray, Corners]] = {}
    for k, gray in grays.items():  # per camera, the first kept image with a board
        if k in views and k[1] not in examples:
            examples[k[1]] = (gray, views[k])
    return Captured(shots, views, missed, examples, {"capture_and_detect": seconds},
                    n_img)


# --------------------------------------------------------------------------- the command

def nominal_model(cfg: Config) -> HeadModel:
    """The controller's model *without* the task file's calibration."""
    from qp_gaze.errors import ModelError
    from qp_gaze.system import robot_key

    try:
        return HeadModel.from_config(cfg.robot, cfg.limits, source=str(cfg.robot_source))
    except ModelError as exc:
        raise ModelError(str(cfg.robot_source), robot_key(cfg, exc.key), exc.message) from None


def calibrate(tasks: str | Path, overrides: list[str] | tuple[str, ...], out: Path,
              images: Path | None = None, opts: Options | None = None,
              log: Callable[[str], None] | None = None) -> Outcome:
    """Calibrate the head of ``tasks`` and write the results to ``out``.

    Raises:
        ConfigError: a bad task file or override.
        CalibrationError: bad images, too few usable views; nothing is written then.
    """
    opts = opts or Options()
    say = log or (lambda s: None)
    if opts.poses < 6:
        raise ConfigError("--poses", "", f"{opts.poses} views per stage cannot determine the "
                          "intrinsics (at least 6; 20 is comfortable)")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", "", f"{out} is a file; give a folder (created if missing)")
    cfg = load_config(tasks, list(overrides))
    model = nominal_model(cfg)
    t_start = time.perf_counter()
    sim = None
    if images is None:
        if cfg.robot.mjcf is None:
            raise ConfigError(str(cfg.source), "robot.mjcf", "calibrating the simulated head "
                              "renders it: give robot.mjcf, or calibrate real images with "
                              "--images DIR")
        from qp_gaze.sim.model_errors import ModelErrors
        from qp_gaze.sim.mujoco import MujocoSim

        n = model.n_joints
        try:
            sim = MujocoSim(cfg.robot.mjcf, model.joint_names, model.lower[:n],
                            model.upper[:n], cfg.sim.physics_hz, cfg.controller.rate_hz,
                            locked=dict(cfg.robot.locked),
                            errors=ModelErrors(**cfg.model_errors.model_dump()))
        except ValueError as exc:  # the scene does not fit the robot section
            raise ConfigError(str(cfg.robot_source), "mjcf", str(exc)) from None
    try:
        if sim is not None:
            if not sim.has_board:
                raise CalibrationError(str(cfg.robot.mjcf), "calibration_board",
                                       "the scene has no chessboard (mocap body "
                                       "'calibration_board'); regenerate it with "
                                       "python robots/generate.py")
            the_plan = plan(model, opts.board, opts.poses, opts.seed)
            say(f"calibrate: {len(the_plan.shots)} shots ({opts.board.describe()}), "
                f"rendering the simulated head (model_errors seed {cfg.model_errors.seed})")
            cap = capture_sim(sim, model, the_plan, opts)
        else:
            say(f"calibrate: reading {images}")
            cap = capture_images(Path(images), model, opts)
        say(f"calibrate: board found in {len(cap.views)} of {cap.n_images} images "
            f"({cap.timings_s['capture_and_detect']:.1f} s); solving")
        eyes = [(e.name, e.narrow, e.wide) for e in model.eyes]
        src = str(images) if images is not None else "simulated images"
        sol = solve(model.joint_names, dict(cfg.robot.locked), _urdf_text(cfg), eyes,
                    dict(model.cameras), cap.shots, cap.views, opts.board, src,
                    opts.prior_mm, opts.prior_deg)
        robot = _robot_name(cfg)
        calib = sol.calibration(robot, str(out / "calibration.yaml"))
        summary = _summary(cfg, model, cap, sol, opts, images)
        if sim is not None:
            from qp_gaze.calibration.truth import compare

            summary["truth"] = compare(sim, sol, model, eyes)
        summary["timings_s"] = {**cap.timings_s, **sol.timings_s,
                                "total": time.perf_counter() - t_start}
    finally:
        if sim is not None:
            sim.close()
    _write(out, calib, summary, cap, sol, cfg, tasks, overrides, images)
    say(f"calibrate: wrote {out / 'calibration.yaml'}, summary.json, report.md "
        f"({summary['timings_s']['total']:.1f} s)")
    return Outcome(out / "calibration.yaml", summary, sol)


def _urdf_text(cfg: Config) -> str:
    return Path(cfg.robot.urdf).read_text(encoding="utf-8")


def _robot_name(cfg: Config) -> str:
    import xml.etree.ElementTree as ET

    return ET.fromstring(_urdf_text(cfg)).get("name", "")


def _key(k: Hashable) -> str:
    if isinstance(k, tuple) and len(k) == 2 and isinstance(k[0], str):
        return f"{k[0]}/{int(k[1]):03d}"
    return str(k)


def _summary(cfg: Config, model: HeadModel, cap: Captured, sol: Solution, opts: Options,
             images: Path | None) -> dict[str, Any]:
    cams = list(model.cameras)
    per_cam: dict[str, Any] = {}
    for c in cams:
        ir = sol.intrinsics[c]
        missed = sorted(_key(k[0]) for k in cap.missed if k[1] == c)
        per_cam[c] = {
            "intrinsics": {"fx": ir.camera.fx, "fy": ir.camera.fy, "cx": ir.camera.cx,
                           "cy": ir.camera.cy},
            "reprojection_rms_px": ir.rms_px,
            "kinematic_fit_rms_px": sol.fit.camera_rms_px.get(c),
            "views_used": len(ir.used),
            "views_aligned": sum(1 for k, v in cap.views.items() if k[1] == c and v.aligned),
            "views_rejected": {_key(k): why for k, why in ir.rejected.items()},
            "images_without_board": missed,
        }
    stereo = {}
    for name, st in sol.stereo.items():
        R, p = st.T_wide_narrow
        from qp_gaze.calibration.geometry import log_so3

        stereo[name] = {"wide": st.wide, "narrow": st.narrow, "rms_px": st.rms_px,
                        "views_used": len(st.used),
                        "views_rejected": {_key(k): w for k, w in st.rejected.items()},
                        "translation_mm": [float(x) * 1000 for x in p],
                        "rotation_deg": [float(np.degrees(x)) for x in log_so3(R)]}
    fit = sol.fit
    params = {k: {"sigma": fit.posterior_sigma[k], "prior_sigma": fit.prior_sigma[k]}
              for k in fit.posterior_sigma if not k.startswith("board")}
    return {
        "tasks": str(cfg.source), "images": str(images) if images else None,
        "model_errors": cfg.model_errors.model_dump() if images is None else None,
        "board": {"cols": opts.board.cols, "rows": opts.board.rows,
                  "square_m": opts.board.square_m},
        "poses": opts.poses,
        "images_total": cap.n_images, "images_with_board": len(cap.views),
        "cameras": per_cam,
        "wide_narrow": stereo,
        "kinematic_fit": {
            "rms_px": fit.rms_px, "views_used": len(fit.used),
            "views_rejected": {f"{_key(k[0])}:{k[1]}": w for k, w in fit.rejected.items()},
            "joint_zero_offsets_deg": {k: float(np.degrees(v)) for k, v in fit.zero.items()},
            "parameters": params,
        },
    }


def _write(out: Path, calib: Any, summary: dict[str, Any], cap: Captured, sol: Solution,
           cfg: Config, tasks: str | Path, overrides: Any, images: Path | None) -> None:
    from qp_gaze.calibration.report import write_report
    from qp_gaze.metrics import write_atomic

    out.mkdir(parents=True, exist_ok=True)
    src = f"--images {images}" if images else "the simulated head"
    header = (f"# qp_gaze calibration of {calib.robot} from {src}, made by\n"
              f"#   qp-gaze calibrate {tasks}"
              + "".join(f" --set {o}" for o in overrides) + "\n"
              "# Use it with the task-file key `calibration: <this file>` (or --set "
              "calibration=<this file>).\n"
              "# cameras: intrinsics [px] (qp_gaze pixels = OpenCV's + 0.5); "
              "joint_zero_offsets_rad: true angle = reading + offset;\n"
              "# joint_origin_corrections: URDF <origin> xyz += translation_m (parent frame), "
              "R <- R*Exp(rotation_rad).\n")
    calib.write(out / "calibration.yaml", header)
    write_atomic(out / "summary.json", json.dumps(summary, indent=1, default=_json) + "\n")
    write_report(out, summary, cap, sol)


def _json(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x).__name__)


__all__ = ["STAND", "Options", "Outcome", "calibrate"]
