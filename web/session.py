"""The demo without its page: the closed loop (MuJoCo), the optional compare loop, one tick,
and the setters every control goes through. No viser here, so it runs and is tested without a
server.

Threads: the control thread calls :meth:`Session.tick`; GUI callbacks (viser's thread pool)
call the setters; the ui and render threads read :attr:`Session.snapshot`. ``lock`` guards the
systems and the loop; ``scene_lock`` is held while a view (the 3-D scene, the GUI panel) is
rebuilt or posed, so a load cannot remove a node mid-update. The session never tells its views
anything while it holds ``lock`` (a view may take ``scene_lock``, and a load takes ``lock``
inside ``scene_lock``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qp_gaze.config import Config, load_config
from qp_gaze.controllers import MODES, make_controller
from qp_gaze.errors import QpGazeError
from qp_gaze.loop import Loop, RunLog
from qp_gaze.system import System, build
from web import task_files
from web.calibration import CalibrationJob
from web.inputs import choice, clamp, finite3, flag, real, seq
from web.settings import (
    BASE_SCALE_MAX,
    BLOCKING_PRESETS,
    CALIBRATION_POSES,
    COMPARE_OFF,
    DEFAULT_TASKS,
    DEMO_PERCEPTION,
    EXPERIMENTS,
    LOG_KEEP,
    MODEL_ERRORS_SEED,
    NOD_FREQ_MAX_HZ,
    NODDING_MODES,
    PERCEPTION_MODES,
    PLOT_DECIMATE,
    PLOT_WINDOW_S,
    RTF_WINDOW_S,
    TELEOP_DEFAULT_WEIGHT,
    TELEOP_MAX_RAD_S,
    TUNABLE,
    WORKSPACE,
    WORKSPACE_TEXT,
)


@dataclass
class Snapshot:
    """What the ui and render threads read, copied out under the lock after each tick."""

    gen: int
    t: float
    q: np.ndarray  # loop.q: head joints + virtual lengths
    sim_q: np.ndarray  # measured head joints (MuJoCo)
    r: np.ndarray
    uv: np.ndarray  # (n_cameras, 2)
    status: str
    tick_s: float
    poses: dict[str, tuple[np.ndarray, np.ndarray]]
    tips: list[np.ndarray]
    compare_q: np.ndarray | None = None
    compare_status: str = ""
    compare_err: float = float("nan")
    compare_links: np.ndarray | None = None
    r_est: np.ndarray | None = None  # the perception's estimate (loop.estimate), if any
    perception: str = ""
    base: tuple[np.ndarray, np.ndarray] | None = None  # (R_wb, p_wb): the head's base pose


@dataclass
class Stats:
    tick_wall: deque = field(default_factory=lambda: deque(maxlen=200))
    rtf: deque = field(default_factory=lambda: deque(maxlen=2000))  # (wall, sim t)
    frames: deque = field(default_factory=lambda: deque(maxlen=60))  # render wall times
    dropped_ticks: int = 0
    ticks: int = 0  # control ticks run by the control thread, since start
    tick_errors: int = 0  # ticks that raised (the control thread carries on)
    last_tick_error: str = ""

    def real_time_factor(self) -> float:
        """Simulated time over wall time, over the last RTF_WINDOW_S seconds."""
        r = list(self.rtf)
        if len(r) < 2:
            return float("nan")
        now = r[-1][0]
        first = next((x for x in r if now - x[0] <= RTF_WINDOW_S), r[0])
        if now - first[0] < 0.2:
            return float("nan")
        return (r[-1][1] - first[1]) / (now - first[0])

    def camera_fps(self) -> float:
        f = list(self.frames)
        if len(f) < 2:
            return 0.0
        if time.perf_counter() - f[-1] > 1.0:
            return 0.0
        return (len(f) - 1) / (f[-1] - f[0])


class View:
    """Something that shows a session (the 3-D scene, the GUI panel). The session tells it
    what changed; it never calls these while holding ``Session.lock``."""

    def rebuild(self) -> None:
        """A task file was (re)loaded: rebuild what depends on the robot. Under scene_lock."""

    def show_settings(self) -> None:
        """Show the loop's actual settings (after a change, a clamp, a refusal, a load)."""

    def show_target(self, p: np.ndarray) -> None:
        """Show the static target at ``p`` [m] (it was just set or dragged)."""


class Session:
    """One closed loop on the MuJoCo sim built from a task file, optionally a compare loop
    (another controller on the kinematic sim, same tasks and target), and the setters.

    Args:
        tasks: the task file to start with (a bad one raises :class:`QpGazeError` here).
    """

    def __init__(self, tasks: str | Path = DEFAULT_TASKS) -> None:
        self.lock = threading.RLock()
        # held while the scene or the GUI's robot parts are rebuilt or posed (the ui thread
        # and GUI callbacks), never inside ``lock``: a load cannot remove a node mid-update
        self.scene_lock = threading.RLock()
        self.stats = Stats()
        self.views: list[View] = []
        self.tasks_path = Path(tasks).resolve()
        self.files = task_files.task_files(self.tasks_path)
        self.message = ""
        self.playing: str | None = None  # task file whose scenario runs, or None (drag)
        self.compare_mode = COMPARE_OFF
        self.perception_mode: str | None = None  # None: the file's (rendered → projected)
        self.model_errors = False  # the switch: the study's errors on the simulated head
        self.base_walking = False  # the switch: the walking preset under the head
        self.base_scale = 1.0  # its amplitudes × this (0 … BASE_SCALE_MAX)
        self.vor: bool | None = None  # the VOR switch (None: the task file's)
        self.calibration: Path | None = None  # the last calibration made here
        self.calibration_robot: str | None = None  # the robot file it was made for
        self.use_calibration = False  # the controller's model uses it
        self.calibrator: CalibrationJob | None = None
        self._retired: list = []  # sims to close on the thread that rendered with them
        self.control_running = False  # set by the control thread while it runs
        self.gen = 0  # bumped whenever the systems are rebuilt
        self.snapshot: Snapshot | None = None
        self.plot: dict[str, deque] = {}
        self.system: System
        self.loop: Loop
        self.cfg: Config
        self.mode: str
        self.compare: tuple[System, Loop] | None = None
        self._load(self.tasks_path)  # raises ConfigError before a server is started

    @property
    def file_label(self) -> str:
        return task_files.label(self.tasks_path)

    # ================================================================== telling the views

    def show_settings(self) -> None:
        for v in self.views:
            v.show_settings()

    def _show_target(self, p: np.ndarray) -> None:
        for v in self.views:
            v.show_target(p)

    def _rebuild_views(self) -> None:
        with self.scene_lock:
            for v in self.views:
                v.rebuild()

    # ================================================================== systems

    def _overrides(self, path: Path, perception: str | None) -> list[str]:
        from qp_gaze.sim.model_errors import study_overrides

        cfg = load_config(path)
        if perception is None:
            perception = DEMO_PERCEPTION[cfg.perception.mode]
        out = [f"perception.mode={perception}"]
        if self.base_walking:
            w = cfg.base_motion.walking
            k = self.base_scale
            out += ["base_motion.kind=walking", f"base_motion.walking.sway_m={k * w.sway_m}",
                    f"base_motion.walking.bob_m={k * w.bob_m}",
                    f"base_motion.walking.yaw_rad={k * w.yaw_rad}",
                    f"base_motion.walking.roll_rad={k * w.roll_rad}"]
        if self.vor is not None and getattr(cfg.tasks, "vor", None) is not None:  # the switch
            out.append(f"tasks.vor.enabled={str(self.vor).lower()}")
        if self.model_errors:
            out += study_overrides(MODEL_ERRORS_SEED)
        if self.use_calibration and self.calibration is not None:
            if cfg.robot_source != self.calibration_robot:  # another robot: not its calibration
                self.use_calibration = False
                self.message = (f"calibration not applied: it was made for "
                                f"{self.calibration_robot}")
            else:
                out.append(f"calibration={self.calibration}")
        return out

    def _load(self, path: Path, play: bool = False, perception: str | None = None) -> None:
        """Build the MuJoCo system from ``path`` (ConfigError leaves the running one alone)."""
        cfg: Config = load_config(path, self._overrides(path, perception))
        system = build(cfg, sim="mujoco")
        teleop = system.tasks.teleop
        if teleop.weight <= 0:
            teleop.weight = TELEOP_DEFAULT_WEIGHT
        teleop.set_velocity(np.zeros(len(teleop.joints)))
        loop = Loop(system)
        start_r, _ = system.scenario.target(0.0)
        if not play:  # the target is the gizmo: static at the scenario's start
            system.scenario.kind = "static"
            system.scenario.position_m = np.clip(start_r, WORKSPACE[:, 0], WORKSPACE[:, 1])
        with self.lock:
            old = getattr(self, "system", None)
            self.cfg, self.system, self.loop = cfg, system, loop
            self.tasks_path = path
            self.mode = cfg.controller.mode
            self.playing = path.name if play else None
            self.gen += 1
            self.stats.rtf.clear()
            self.stats.tick_wall.clear()
            self._reset_plot()
            if self.compare_mode != COMPARE_OFF:
                self._build_compare(self.compare_mode)
            self.perception_mode = cfg.perception.mode
            if old is not None and old.sim is not system.sim:
                self._retire(old.sim)

    def _retire(self, sim) -> None:
        """Close a replaced sim on the control thread (its renderers belong to that thread)."""
        if self.control_running:
            self._retired.append(sim)
        else:
            sim.close()

    def close_retired(self) -> None:
        """Close the sims replaced since the last call (on the control thread)."""
        while self._retired:
            self._retired.pop().close()

    def close(self) -> None:
        """Close every sim (once the control thread has stopped, or on it as it ends)."""
        if self.calibrator is not None:
            self.calibrator.cancel()
        with self.lock:
            for sim in [*self._retired, self.system.sim]:
                sim.close()
            self._retired.clear()

    def _build_compare(self, mode: str) -> None:
        """A second head (kinematic sim) on the same target and the same task objects; it
        cannot render, so `rendered` perception becomes `projected` for it."""
        cfg = self.cfg.model_copy(deep=True)
        if cfg.perception.mode == "rendered":
            cfg.perception.mode = "projected"
        # what only the MuJoCo scene has: the occluder and a perturbed head
        cfg.scenario.occlusion_s = []
        for key in ("link_offset_mm", "joint_offset_deg", "camera_mount_deg", "focal_pct",
                    "principal_px"):
            setattr(cfg.model_errors, key, 0.0)
        cfg.calibration = None  # of the perturbed head; the compare head is the nominal one
        cfg.base_motion.kind = "fixed"  # a kinematic sim has no base to move
        cfg.sim.kind = "kinematic"
        s = build(cfg, mode=mode, sim="kinematic")
        s.tasks = self.system.tasks  # nodding, teleop, weights: one set for both heads
        s.controller = make_controller(self.cfg.controller, s.model, s.tasks, self.cfg.robot,
                                       mode)
        s.scenario = self.system.scenario  # the same target (dragged or scripted)
        cl = Loop(s)
        cl.k = self.loop.k
        cl.q = self.loop.q.copy()
        s.sim.reset(cl.q[: s.model.n_joints])
        self.compare = (s, cl)

    def _reset_plot(self) -> None:
        n = int(PLOT_WINDOW_S * self.cfg.controller.rate_hz / PLOT_DECIMATE)
        keys = ["t", "err_left", "err_right", "err_compare",
                *[f"q:{j}" for j in self.system.model.joint_names]]
        self.plot = {k: deque(maxlen=n) for k in keys}

    # ================================================================== one tick

    def tick(self) -> None:
        """One control tick of the main loop (and the compare loop), then a snapshot."""
        with self.lock:
            t0 = time.perf_counter()
            self.loop.tick()
            self.stats.tick_wall.append(time.perf_counter() - t0)
            if self.compare is not None:
                self.compare[1].tick()
            self.take_snapshot()
            for lp in [self.loop, *([self.compare[1]] if self.compare else [])]:
                if len(lp.log.t) > LOG_KEEP:
                    lp.log = RunLog(lp.log.joint_names, lp.log.cameras)

    def narrow_errors(self, uv: np.ndarray, system: System | None = None) -> list[float]:
        """Pixel distance of the target from the image centre in each eye's narrow camera."""
        m = (system or self.system).model
        cams = list(m.cameras)
        out = []
        for eye in m.eyes:
            cam = m.cameras[eye.narrow]
            u, v = uv[cams.index(eye.narrow)]
            out.append(float(math.hypot(u - cam.cx, v - cam.cy)))
        return out

    def take_snapshot(self) -> None:
        """Copy out what the ui and render threads show (under the lock)."""
        s, lp = self.system, self.loop
        m, sim = s.model, s.sim
        log = lp.log
        if log.t:
            uv, status, tick_s, r = log.uv[-1], log.status[-1], log.tick_s[-1], log.r[-1]
        else:
            r = s.scenario.target(lp.t)[0]
            uv = np.full((len(m.cameras), 2), np.nan)
            status, tick_s = "not started", 0.0
        poses = {c: sim.camera_pose(c) for c in m.cameras}
        base = getattr(sim, "base_pose", None)
        axis = np.asarray(self.cfg.robot.optical_axis, float)
        n = m.n_joints
        tips = []
        for e, eye in enumerate(m.eyes):
            R, p = poses[eye.narrow]
            tips.append(p + lp.q[n + e] * (R @ axis))
        snap = Snapshot(self.gen, lp.t, lp.q.copy(), sim.q, np.asarray(r, float).copy(),
                        np.asarray(uv, float), status, tick_s, poses, tips)
        if base is not None:
            snap.base = base()
        est = getattr(lp, "estimate", None)
        if est is not None:
            snap.r_est = np.asarray(est.r, float).copy()
            snap.perception = str(est.status)
        if self.compare is not None:
            cs, cl = self.compare
            snap.compare_q = cl.q.copy()
            if cl.log.t:
                snap.compare_status = cl.log.status[-1]
                snap.compare_err = max(self.narrow_errors(cl.log.uv[-1], cs))
            snap.compare_links = self._compare_link_points(cs, cl.q)
        self.snapshot = snap
        if lp.k % PLOT_DECIMATE == 0 and log.t:
            errs = self.narrow_errors(snap.uv)
            P = self.plot
            P["t"].append(snap.t)
            P["err_left"].append(errs[0])
            P["err_right"].append(errs[-1] if len(errs) > 1 else float("nan"))
            P["err_compare"].append(snap.compare_err)
            lo, hi = m.lower[:n], m.upper[:n]
            x = (2 * snap.q[:n] - (lo + hi)) / (hi - lo)  # −1 / +1 at the limits
            for j, name in enumerate(m.joint_names):
                P[f"q:{name}"].append(float(x[j]))

    def _compare_link_points(self, cs: System, q: np.ndarray) -> np.ndarray:
        """Narrow camera → tip for the compare head, from its model (a kinematic sim has no
        cameras; the compare controller has just updated the model at q). Under the lock."""
        axis = np.asarray(self.cfg.robot.optical_axis, float)
        n = cs.model.n_joints
        pts = []
        for e, eye in enumerate(cs.model.eyes):
            R, p = cs.model.camera_pose(eye.narrow)
            pts.append([p, p + q[n + e] * (R @ axis)])
        return np.array(pts)

    # ================================================================== setters (GUI → loop)

    def _set_controller(self, mode: str) -> None:
        """Rebuild the main controller as ``mode`` (under the lock)."""
        with self.lock:
            s = self.system
            s.controller = make_controller(self.cfg.controller, s.model, s.tasks, self.cfg.robot,
                                           mode)
            self.mode = mode

    def set_mode(self, mode: str) -> None:
        """The main head's controller: ``qp``, ``pinv`` or ``placo``, rebuilt at once."""
        self._set_controller(choice(mode, MODES, "mode"))
        self.show_settings()

    def set_compare(self, mode: str) -> None:
        """``off``, or a compare head driven by that mode (kinematic sim, same tasks)."""
        mode = choice(mode, (COMPARE_OFF, *MODES), "compare")
        with self.lock:
            self.compare_mode = mode
            self.compare = None
            if mode != COMPARE_OFF:
                self._build_compare(mode)
        self.show_settings()

    def set_nodding(self, mode: str | None = None, amplitude_rad: float | None = None,
                    frequency_hz: float | None = None) -> None:
        """Nodding mode, amplitude [rad] (up to the nodding joint's smaller limit) and
        frequency [Hz] (0–2); None leaves a value as it is."""
        with self.lock:
            nod = self.system.tasks.nodding
            if mode is not None:
                nod.mode = choice(mode, NODDING_MODES, "nodding mode")
            if amplitude_rad is not None:
                nod.amplitude_rad = self._clamped(amplitude_rad, 0.0, self.nod_amplitude_max,
                                                  "nodding amplitude")
            if frequency_hz is not None:
                nod.frequency_hz = self._clamped(frequency_hz, 0.0, NOD_FREQ_MAX_HZ,
                                                 "nodding frequency")
        self.show_settings()

    def _clamped(self, value, lo: float, hi: float, what: str) -> float:
        """:func:`~web.inputs.clamp`, and say so on the message line when the value was out
        of range."""
        x = clamp(value, lo, hi, what)
        if x != float(value):
            self.message = f"{what}: {float(value):g} clamped to [{lo:g}, {hi:g}]"
        return x

    @property
    def nod_amplitude_max(self) -> float:
        m = self.system.model
        i = m.index(self.system.tasks.nodding.joint)
        return float(min(abs(m.lower[i]), abs(m.upper[i])))

    def teleop_limit(self, joint: str) -> float:
        m = self.system.model
        return float(min(TELEOP_MAX_RAD_S, m.velocity_limit[m.index(joint)]))

    def set_teleop(self, velocities) -> None:
        """Null-space velocities [rad/s] of the teleop joints, each clamped to its limit."""
        with self.lock:
            tel = self.system.tasks.teleop
            v = seq(velocities, len(tel.joints), "teleop velocities")
            v = np.array([self._clamped(x, -self.teleop_limit(j), self.teleop_limit(j),
                                        f"teleop {j}")
                          for x, j in zip(v, tel.joints, strict=True)])
            tel.set_velocity(v)
        self.show_settings()

    def set_param(self, task: str, attr: str, value) -> None:
        """A tunable task attribute (``TUNABLE``), clamped to its range; bools stay bools."""
        if (task, attr) not in TUNABLE:
            raise ValueError(f"{task}.{attr} is not tunable; tunable: {sorted(TUNABLE)}")
        rng = TUNABLE[(task, attr)]
        if rng is None:
            value = flag(value, f"{task}.{attr}")
        else:
            value = self._clamped(value, rng[0], rng[1], f"{task}.{attr}")
        with self.lock:
            setattr(getattr(self.system.tasks, task), attr, value)
            if (task, attr) == ("gaze", "weight"):
                # placo reads the gaze weight when it is built: rebuild the controllers
                self._set_controller(self.mode)
                if self.compare is not None:
                    self._build_compare(self.compare_mode)
        self.show_settings()

    def set_target(self, position) -> np.ndarray:
        """Put the (static) target at ``position`` [m], clamped to the workspace; stops a
        playing experiment. Returns the position used."""
        raw = finite3(position)
        p = np.clip(raw, WORKSPACE[:, 0], WORKSPACE[:, 1])
        if not np.array_equal(p, raw):
            self.message = (f"target {tuple(round(float(x), 3) for x in raw)} clamped to the "
                            f"workspace {WORKSPACE_TEXT}")
        with self.lock:
            sc = self.system.scenario
            sc.kind = "static"
            sc.position_m = p.copy()
            self.playing = None
        self._show_target(p)
        return p

    def set_blocking(self, preset: str) -> list[str]:
        """A blocking preset (``BLOCKING_PRESETS``: none, eyes only, neck only): the joints it
        names are held still (hard bounds), the others keep the target foveated. Returns the
        blocked joints."""
        choice(preset, tuple(BLOCKING_PRESETS), "blocking")
        with self.lock:
            b = self.loop.behaviour
            b.release()
            if BLOCKING_PRESETS[preset]:
                b.block(BLOCKING_PRESETS[preset])
            blocked = b.blocked
        self.message = f"blocked: {', '.join(blocked)}" if blocked else "no joint blocked"
        self.show_settings()
        return blocked

    @property
    def blocking_preset(self) -> str | None:
        """The preset the blocked joints match, or None (blocked some other way)."""
        b, m = self.loop.behaviour, self.system.model
        blocked = set(b.blocked)
        for name, groups in BLOCKING_PRESETS.items():
            want = {j for g in groups for j in (m.neck_joints if g == "neck" else m.eye_joints)}
            if blocked == want:
                return name
        return None

    def look_at_pixel(self, camera: str, uv) -> np.ndarray:
        """Look at what ``camera`` shows at pixel ``uv`` [px], at the depth the eyes converge
        at now; held until :meth:`track`. Returns the world point."""
        u, v = (real(x, f"pixel {k}") for k, x in zip("uv", uv, strict=True))
        with self.lock:
            p = self.loop.behaviour.look_at_pixel(camera, (u, v))
        self.message = (f"looking at ({u:.0f}, {v:.0f}) of {camera}: "
                        f"{tuple(round(float(x), 3) for x in p)} m (Track resumes)")
        self.show_settings()
        return p

    def track(self) -> None:
        """Follow the target again (after a pixel command)."""
        with self.lock:
            self.loop.behaviour.track()
        self.message = "tracking the target"
        self.show_settings()

    def drag_target(self, position) -> np.ndarray:
        """What the gizmo's callback does: the same as :meth:`set_target`."""
        return self.set_target(position)

    def load_file(self, name: str) -> None:
        """Load a task file offered by the GUI (tasks/*.yaml or the --tasks file)."""
        self._load_and_report(task_files.resolve(name, self.files), play=False)

    def play(self, name: str) -> None:
        """Play one of the paper's experiments: its task file with its own target motion."""
        path = task_files.in_tasks(choice(name, tuple(EXPERIMENTS.values()), "experiment"))
        self._load_and_report(path, play=True)

    def reset(self) -> None:
        """Reload the current file: head at its start pose, t = 0, controls from the YAML."""
        self._load_and_report(self.tasks_path, play=self.playing is not None)

    def set_perception(self, mode: str) -> None:
        """Restart the current file with another perception mode (a new Perception is built)."""
        choice(mode, PERCEPTION_MODES, "perception")
        self._load_and_report(self.tasks_path, play=self.playing is not None, perception=mode)

    def _reload_or_restore(self, before: dict[str, Any]) -> None:
        """Restart the current file with the session's settings; if that fails, put the
        attributes in ``before`` back (name → value), show the settings and re-raise."""
        try:
            self._load_and_report(self.tasks_path, play=self.playing is not None,
                                  perception=self.perception_mode)
        except (QpGazeError, ValueError):
            for name, value in before.items():
                setattr(self, name, value)
            self.show_settings()
            raise

    # ------------------------------------------------------------------ model errors, calibration

    def set_model_errors(self, on) -> None:
        """Put the calibration study's model errors on the simulated head (or take them off)
        and restart the current file. A calibration made of the perturbed head no longer
        applies once they are off."""
        on = flag(on, "model errors")
        if on == self.model_errors:
            return
        before = {"model_errors": self.model_errors, "use_calibration": self.use_calibration}
        self.model_errors = on
        if not on:
            self.use_calibration = False
        self._reload_or_restore(before)
        self.message = ("model errors on the simulated head (links ±3 mm, joint zeros ±1°, "
                        "mounts ±1°, focal ±2 %, principal points ±5 px)" if on else
                        "model errors off")
        self.show_settings()

    # ------------------------------------------------------------------ moving base, VOR

    def set_base_motion(self, on=None, scale=None) -> None:
        """The walking preset under the head on or off, its amplitudes × ``scale`` (0–2,
        clamped); None leaves a value as it is. Restarts the current file (the MuJoCo scene
        gets its base joints); the previous settings stay if that fails."""
        before = (self.base_walking, self.base_scale)
        if on is not None:
            self.base_walking = flag(on, "base motion")
        if scale is not None:
            self.base_scale = self._clamped(scale, 0.0, BASE_SCALE_MAX, "base motion scale")
        if (self.base_walking, self.base_scale) == before or not (self.base_walking
                                                                  or before[0]):
            self.show_settings()
            return
        self._reload_or_restore({"base_walking": before[0], "base_scale": before[1]})
        self.message = (f"walking base × {self.base_scale:g}" if self.base_walking
                        else "base fixed")
        self.show_settings()

    def set_vor(self, on) -> None:
        """The VOR (the IMU's base twist as the gaze task's feed-forward) on or off, in the
        running loop; kept across restarts."""
        on = flag(on, "VOR")
        with self.lock:
            vor = self.system.tasks.get("vor")
            if vor is None:
                raise ValueError("this task file has no vor task (tasks: vor: {kind: vor})")
            vor.enabled = on
            self.vor = on
        self.show_settings()

    @property
    def vor_enabled(self) -> bool:
        vor = self.system.tasks.get("vor")
        return bool(vor is not None and vor.enabled)

    def set_use_calibration(self, on) -> None:
        """Let the controller's model use the last calibration (or not); restarts the file."""
        on = flag(on, "use calibration")
        if on and self.calibration is None:
            raise ValueError("no calibration yet: press Calibrate first")
        if on == self.use_calibration:
            return
        self.use_calibration = on
        self._reload_or_restore({"use_calibration": not on})  # else the one before runs
        self.message = f"calibration {'applied' if on else 'off'}"
        self.show_settings()

    def calibrate(self, out: Path | None = None, poses: int = CALIBRATION_POSES,
                  **job: int) -> CalibrationJob:
        """Calibrate the simulated head as it is now (model errors or not) in a child process
        (``job``: :class:`CalibrationJob`'s ``workers``, ``niceness``); applied once it
        succeeded. The progress is :attr:`calibration_status`."""
        from web.settings import CALIBRATION_DIR

        if self.calibrator is not None and self.calibrator.running:
            raise ValueError("a calibration is already running")
        from qp_gaze.sim.model_errors import study_overrides

        sets = study_overrides(MODEL_ERRORS_SEED) if self.model_errors else []
        out = Path(out) if out is not None else CALIBRATION_DIR / self.tasks_path.stem
        robot = self.cfg.robot_source
        self.calibrator = CalibrationJob(self.tasks_path, sets, out, poses,
                                         lambda j: self._calibrated(j, robot), **job)
        self.message = "calibrating the simulated head …"
        self.show_settings()
        return self.calibrator

    def _calibrated(self, job: CalibrationJob, robot: str | None) -> None:
        """The child has exited (its reader thread): apply the calibration if it succeeded."""
        if not job.ok:
            self.message = f"calibration {job.status}: {job.error}" if job.error else (
                f"calibration {job.status}")
            self.show_settings()
            return
        self.calibration, self.calibration_robot = job.calibration_path, robot
        self.use_calibration = False
        try:
            self.set_use_calibration(True)
        except (QpGazeError, ValueError):
            return  # _load_and_report has said why
        self.message = f"calibration applied: {job.calibration_path}"
        self.show_settings()

    @property
    def calibration_status(self) -> str:
        job = self.calibrator
        if job is None:
            return "not calibrated"
        if job.running:
            return f"calibrating: {job.status}"
        if not job.ok:
            return f"calibration {job.status}" + (f": {job.error}" if job.error else "")
        return ("calibrated" + (", applied" if self.use_calibration else ", not applied"))

    def _load_and_report(self, path: Path, play: bool, perception: str | None = None) -> None:
        with self.scene_lock:  # the ui thread waits: no pose of a half-replaced robot
            try:
                self._load(path, play, perception)
            except (QpGazeError, ValueError) as exc:
                self.message = f"could not load {path.name}: {exc}"
                self.show_settings()
                raise
            self.message = f"loaded {path.name}" + (" (playing its scenario)" if play else "")
            self._rebuild_views()
        self.show_settings()
