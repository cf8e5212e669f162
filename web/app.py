"""qp_gaze in the browser: the MuJoCo closed loop in real time, driven from a viser page.

    python web/app.py [--host 127.0.0.1] [--port 8080] [--tasks tasks/default.yaml]

Three threads besides viser's own: the **control** thread ticks ``qp_gaze.Loop`` at the task
file's ``controller.rate_hz`` against the wall clock (MuJoCo, ``sim.kind = mujoco``), the
**render** thread draws the four cameras with ``MujocoSim.render`` on a shadow copy of the
simulation (so rendering never holds up a control tick), and the **ui** thread poses the scene,
the plots and the status line. Every GUI callback goes through one of :class:`Demo`'s setters,
which range-check on the server and change the running loop under its lock.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import multiprocessing
import numbers
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # `python web/app.py`: import this checkout's qp_gaze and web/
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede `import mujoco`

import numpy as np  # noqa: E402
import viser  # noqa: E402
import viser.transforms as vtf  # noqa: E402

from qp_gaze.config import Config, load_config  # noqa: E402
from qp_gaze.controllers import MODES, make_controller  # noqa: E402
from qp_gaze.errors import QpGazeError  # noqa: E402
from qp_gaze.loop import Loop, RunLog  # noqa: E402
from qp_gaze.system import System, build  # noqa: E402
from web import render_worker  # noqa: E402
from web.head_scene import HeadScene, Urdf  # noqa: E402

TASKS_DIR = ROOT / "tasks"
DEFAULT_TASKS = TASKS_DIR / "default.yaml"
LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}

# The paper's experiments, one button each (label → task file in tasks/).
EXPERIMENTS = {
    "Distance sweep (Table I)": "distance_sweep.yaml",
    "Nodding (III-B)": "nodding.yaml",
    "Joint-limit sinusoid (III-C)": "joint_limits.yaml",
}
NODDING_MODES = ("off", "secondary", "disturbance")
PERCEPTION_MODES = ("truth", "projected", "rendered")
# `rendered` perception renders both wide cameras at 640 × 480 at the vision rate inside the
# control tick: far from real time on a 2-core machine, so the demo starts such files on
# `projected` (the same pixels by projection, the same triangulation and filter); the
# Perception drop-down still offers `rendered`.
DEMO_PERCEPTION = {"truth": "truth", "projected": "projected", "rendered": "projected"}
COMPARE_OFF = "off"
# Where the target may be put [m] (world: x forward, y left, z up): in front of the head.
WORKSPACE = np.array([[0.15, 6.0], [-3.0, 3.0], [0.0, 3.5]])
WORKSPACE_TEXT = "x 0.15–6, y ±3, z 0–3.5 m"
NOD_FREQ_MAX_HZ = 2.0
TELEOP_MAX_RAD_S = 0.5
TELEOP_DEFAULT_WEIGHT = 0.01  # used when the task file gives teleop no weight
# (task, attribute) → (min, max) for the tuning inputs; bools are listed with None.
TUNABLE: dict[tuple[str, str], tuple[float, float] | None] = {
    ("gaze", "weight"): (1e-6, 1e3),
    ("gaze", "kp"): (0.0, 50.0),
    ("nodding", "weight"): (0.0, 1e3),
    ("nodding", "kn"): (0.0, 50.0),
    ("joint_limits", "enabled"): None,
    ("joint_limits", "weight"): (0.0, 1e3),
    ("joint_limits", "ka"): (0.0, 100.0),
    ("posture", "weight"): (0.0, 1e3),
    ("posture", "gain"): (0.0, 20.0),
    ("teleop", "weight"): (0.0, 1e3),
}
RENDER_SIZE = (200, 150)  # per camera [px]; the intrinsics are scaled to it
RENDER_FPS = 20.0
UI_HZ = 15.0
PLOT_EVERY = 3  # ui ticks per plot update
PLOT_WINDOW_S = 10.0
PLOT_DECIMATE = 2  # keep every 2nd control tick in the plot buffers
LOG_KEEP = 200  # trim loop.log to a fresh RunLog beyond this many rows
MAX_LAG_S = 0.5  # the control thread catches up on late ticks; beyond this it drops them
RTF_WINDOW_S = 3.0  # the real-time factor is measured over this much wall time


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _real(value, what: str) -> float:
    """``value`` as a finite float; anything else (a string, None, a list, NaN, ±inf) raises
    ValueError. Bools count as numbers (0/1)."""
    if isinstance(value, str) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what}: need a number, got {_short(value)}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{what}: need a number, got {_short(value)}") from None
    if not math.isfinite(x):
        raise ValueError(f"{what}: {x} is not a finite number")
    return x


def _seq(v, n: int, what: str) -> list:
    """``v`` as a list of ``n`` items (a list, tuple or 1-D array), else ValueError."""
    if ((isinstance(v, np.ndarray) and v.ndim == 1) or isinstance(v, list | tuple)) \
            and len(v) == n:
        return list(v)
    raise ValueError(f"{what}: need {n} numbers, got {_short(v)}")


def _finite3(v, what: str = "target") -> np.ndarray:
    return np.array([_real(x, f"{what} {c}") for x, c in zip(_seq(v, 3, what), "xyz",
                                                                 strict=True)])


def _clamp(value: float, lo: float, hi: float, what: str) -> float:
    return min(max(_real(value, what), lo), hi)


def _choice(value, choices, what: str) -> str:
    """``value`` if it is one of ``choices`` (strings); otherwise ValueError."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{what} must be one of {list(choices)}, got {_short(value)}")
    return value


def _in_tasks_dir(path: Path) -> bool:
    """Whether ``path``, with every symlink followed, is a file directly in tasks/."""
    try:
        real = path.resolve(strict=True)
    except (OSError, RuntimeError):
        return False
    return real.parent == TASKS_DIR.resolve() and real.is_file()


def task_files(extra: Path | None = None) -> list[str]:
    """The task files the GUI offers: tasks/*.yaml (plus the --tasks file, if elsewhere)."""
    names = sorted(p.name for p in TASKS_DIR.glob("*.yaml") if _in_tasks_dir(p))
    if extra is not None and extra.resolve().parent != TASKS_DIR.resolve():
        names.append(str(extra.resolve()))
    return names


def error_colour(err_px: float) -> tuple[int, int, int]:
    """Green (0 px) → yellow (10 px) → red (≥ 30 px); magenta when the target is not seen."""
    if not math.isfinite(err_px):
        return (220, 0, 220)
    if err_px <= 10.0:
        a = err_px / 10.0
        return (int(40 + 215 * a), 200, 40)
    a = min((err_px - 10.0) / 20.0, 1.0)
    return (255, int(200 * (1 - a)), 40)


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


@dataclass
class Stats:
    tick_wall: deque = field(default_factory=lambda: deque(maxlen=200))
    rtf: deque = field(default_factory=lambda: deque(maxlen=2000))  # (wall, sim t)
    frames: deque = field(default_factory=lambda: deque(maxlen=60))  # render wall times
    dropped_ticks: int = 0
    ticks: int = 0  # control ticks run by the control thread, since start
    tick_errors: int = 0  # ticks that raised (the control thread carries on)
    last_tick_error: str = ""


class Demo:
    """The whole app: one closed loop (MuJoCo), optionally a compare loop, and the viser page.

    Args:
        tasks: the task file to start with.
        host, port: where viser listens (port 0: any free port).
        start: start the control, render and ui threads (tests drive ``tick()`` themselves
            with ``start=False``).
    """

    def __init__(self, tasks: str | Path = DEFAULT_TASKS, host: str = "127.0.0.1",
                 port: int = 8080, start: bool = True, render: bool = True) -> None:
        self.lock = threading.RLock()
        # held while the scene or the GUI's robot parts are rebuilt or posed (the ui thread
        # and GUI callbacks), never inside ``lock``: a load cannot remove a node mid-update
        self.scene_lock = threading.RLock()
        self.stop_event = threading.Event()
        self.stats = Stats()
        self._quiet = threading.local()  # set while the server itself assigns GUI values
        self.tasks_path = Path(tasks).resolve()
        self.files = task_files(self.tasks_path)
        self.message = ""
        self.playing: str | None = None  # task file whose scenario runs, or None (drag)
        self.compare_mode = COMPARE_OFF
        self.perception_mode: str | None = None  # None: the file's (rendered → projected)
        self._retired: list = []  # sims to close on the thread that rendered with them
        self._control_running = False
        self.gen = 0  # bumped whenever the systems are rebuilt
        self.snapshot: Snapshot | None = None
        self.plot: dict[str, deque] = {}
        self.system: System
        self.loop: Loop
        self.compare: tuple[System, Loop] | None = None
        self._load(self.tasks_path)  # raises ConfigError before a server is started

        self.server = viser.ViserServer(host=host, port=port, label="qp_gaze", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (0.75, -1.75, 1.95)
        self.server.initial_camera.look_at = (0.6, 0.0, 1.45)
        self._build_scene()
        self._build_gui()
        self._take_snapshot()
        self._render_enabled = render
        self._threads: list[threading.Thread] = []
        if start:
            self.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.port}"

    # ================================================================== systems

    def _resolve_file(self, name: str) -> Path:
        """The path of a task file the GUI offers. Anything else is refused: a name not in
        the list (``../robots/x.yaml``, ``/etc/passwd``), and a listed tasks/ file that has
        since become a symlink out of tasks/ (or vanished)."""
        name = _choice(name, self.files, "task file")
        p = Path(name)
        if p.is_absolute():  # the --tasks file given on the command line
            if not p.resolve().is_file():
                raise ValueError(f"task file {name} is gone")
            return p
        p = TASKS_DIR / name
        if not _in_tasks_dir(p):
            raise ValueError(f"task file {name} is not a file in tasks/ (a symlink out?)")
        return p

    def _overrides(self, path: Path, perception: str | None) -> list[str]:
        if perception is None:
            perception = DEMO_PERCEPTION[load_config(path).perception.mode]
        return [f"perception.mode={perception}"]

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
            self.urdf = Urdf.parse(cfg.robot.urdf)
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
        if self._control_running:
            self._retired.append(sim)
        else:
            sim.close()

    def _build_compare(self, mode: str) -> None:
        """A second head (kinematic sim) on the same target and the same task objects; it
        cannot render, so `rendered` perception becomes `projected` for it."""
        cfg = self.cfg.model_copy(deep=True)
        if cfg.perception.mode == "rendered":
            cfg.perception.mode = "projected"
        # what only the MuJoCo scene has: the occluder and a perturbed head
        cfg.scenario.occlusion_s = []
        for key in ("link_offset_mm", "joint_offset_deg", "camera_mount_deg"):
            setattr(cfg.model_errors, key, 0.0)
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

    # ------------------------------------------------------------------ one tick

    def tick(self) -> None:
        """One control tick of the main loop (and the compare loop), then a snapshot."""
        with self.lock:
            t0 = time.perf_counter()
            self.loop.tick()
            self.stats.tick_wall.append(time.perf_counter() - t0)
            if self.compare is not None:
                self.compare[1].tick()
            self._take_snapshot()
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

    def _take_snapshot(self) -> None:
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
        axis = np.asarray(self.cfg.robot.optical_axis, float)
        n = m.n_joints
        tips = []
        for e, eye in enumerate(m.eyes):
            R, p = poses[eye.narrow]
            tips.append(p + lp.q[n + e] * (R @ axis))
        snap = Snapshot(self.gen, lp.t, lp.q.copy(), sim.q, np.asarray(r, float).copy(),
                        np.asarray(uv, float), status, tick_s, poses, tips)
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

    # ================================================================== setters (GUI → loop)

    def set_mode(self, mode: str) -> None:
        mode = _choice(mode, MODES, "mode")
        with self.lock:
            s = self.system
            s.controller = make_controller(self.cfg.controller, s.model, s.tasks, self.cfg.robot,
                                           mode)
            self.mode = mode
        self._sync_gui()

    def set_compare(self, mode: str) -> None:
        mode = _choice(mode, (COMPARE_OFF, *MODES), "compare")
        with self.lock:
            self.compare_mode = mode
            self.compare = None
            if mode != COMPARE_OFF:
                self._build_compare(mode)
        with self.scene_lock:
            self._sync_compare_head()
        self._sync_gui()

    def set_nodding(self, mode: str | None = None, amplitude_rad: float | None = None,
                    frequency_hz: float | None = None) -> None:
        with self.lock:
            nod = self.system.tasks.nodding
            if mode is not None:
                nod.mode = _choice(mode, NODDING_MODES, "nodding mode")
            if amplitude_rad is not None:
                nod.amplitude_rad = self._clamped(amplitude_rad, 0.0, self.nod_amplitude_max,
                                                  "nodding amplitude")
            if frequency_hz is not None:
                nod.frequency_hz = self._clamped(frequency_hz, 0.0, NOD_FREQ_MAX_HZ,
                                                 "nodding frequency")
        self._sync_gui()

    def _clamped(self, value, lo: float, hi: float, what: str) -> float:
        """:func:`_clamp`, and say so on the message line when the value was out of range."""
        x = _clamp(value, lo, hi, what)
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
        with self.lock:
            tel = self.system.tasks.teleop
            v = _seq(velocities, len(tel.joints), "teleop velocities")
            v = np.array([self._clamped(x, -self.teleop_limit(j), self.teleop_limit(j),
                                        f"teleop {j}")
                          for x, j in zip(v, tel.joints, strict=True)])
            tel.set_velocity(v)
        self._sync_gui()

    def set_param(self, task: str, attr: str, value) -> None:
        if (task, attr) not in TUNABLE:
            raise ValueError(f"{task}.{attr} is not tunable; tunable: {sorted(TUNABLE)}")
        rng = TUNABLE[(task, attr)]
        if rng is None:
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{task}.{attr}: need true or false, got {_short(value)}")
            value = bool(value)
        else:
            value = self._clamped(value, rng[0], rng[1], f"{task}.{attr}")
        with self.lock:
            setattr(getattr(self.system.tasks, task), attr, value)
            if (task, attr) == ("gaze", "weight"):
                # placo reads the gaze weight when it is built: rebuild the controllers
                self.set_mode(self.mode)
                if self.compare is not None:
                    self._build_compare(self.compare_mode)
        self._sync_gui()

    def set_target(self, position) -> np.ndarray:
        """Put the (static) target at ``position`` [m], clamped to the workspace; stops a
        playing experiment. Returns the position used."""
        raw = _finite3(position)
        p = np.clip(raw, WORKSPACE[:, 0], WORKSPACE[:, 1])
        if not np.array_equal(p, raw):
            self.message = (f"target {tuple(round(float(x), 3) for x in raw)} clamped to the "
                            f"workspace {WORKSPACE_TEXT}")
        with self.lock:
            sc = self.system.scenario
            sc.kind = "static"
            sc.position_m = p.copy()
            self.playing = None
        self._sync_target(p)
        return p

    def drag_target(self, position) -> np.ndarray:
        """What the gizmo's callback does: the same as :meth:`set_target`."""
        return self.set_target(position)

    def load_file(self, name: str) -> None:
        """Load a task file offered by the GUI (tasks/*.yaml or the --tasks file)."""
        self._load_and_report(self._resolve_file(name), play=False)

    def play(self, name: str) -> None:
        """Play one of the paper's experiments: its task file with its own target motion."""
        _choice(name, tuple(EXPERIMENTS.values()), "experiment")
        self._load_and_report(TASKS_DIR / name, play=True)

    def reset(self) -> None:
        """Reload the current file: head at its start pose, t = 0, controls from the YAML."""
        self._load_and_report(self.tasks_path, play=self.playing is not None)

    def set_perception(self, mode: str) -> None:
        """Restart the current file with another perception mode (a new Perception is built)."""
        _choice(mode, PERCEPTION_MODES, "perception")
        self._load_and_report(self.tasks_path, play=self.playing is not None, perception=mode)

    def _load_and_report(self, path: Path, play: bool, perception: str | None = None) -> None:
        with self.scene_lock:  # the ui thread waits: no pose of a half-replaced robot
            try:
                self._load(path, play, perception)
            except (QpGazeError, ValueError) as exc:
                self.message = f"could not load {path.name}: {exc}"
                self._sync_gui()
                raise
            self.message = f"loaded {path.name}" + (" (playing its scenario)" if play else "")
            self._rebuild_robot_views()
        self._sync_gui()

    # ================================================================== scene

    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.add_grid("/grid", width=4.0, height=4.0, cell_size=0.25, position=(1.0, 0.0, 0.0))
        self.target_ball = sc.add_icosphere("/target", radius=0.03, color=(230, 20, 20),
                                            position=tuple(self.snapshot_r()))
        self.estimate_ball = sc.add_icosphere("/estimate", radius=0.018, color=(255, 160, 0),
                                              opacity=0.6, position=tuple(self.snapshot_r()))
        self.gizmo = sc.add_transform_controls(
            "/target_gizmo", scale=0.25, disable_rotations=True, depth_test=False,
            position=tuple(self.snapshot_r()),
            translation_limits=tuple(map(tuple, WORKSPACE)))  # type: ignore[arg-type]

        @self.gizmo.on_update
        def _(event) -> None:
            if event.client is None:  # a late update from a client that has gone: ignore
                return
            self._gui_call(self.drag_target, event.target.position)

        self.links = sc.add_line_segments(
            "/virtual_links", points=np.zeros((2, 2, 3)), colors=(0, 200, 0), thickness=0.004)
        self.compare_links = sc.add_line_segments(
            "/compare_links", points=np.zeros((2, 2, 3)), colors=(90, 140, 255),
            thickness=0.003, visible=False)
        self.head: HeadScene | None = None
        self.compare_head: HeadScene | None = None
        self.frustums: dict[str, viser.CameraFrustumHandle] = {}
        self._rebuild_robot_scene()

    def snapshot_r(self) -> np.ndarray:
        return self.system.scenario.target(self.loop.t)[0]

    def _rebuild_robot_scene(self) -> None:
        sc = self.server.scene
        if self.head is not None:
            self.head.remove()
        self.head = HeadScene(self.server, self.urdf, "/head")
        for f in self.frustums.values():
            f.remove()
        self.frustums = {}
        m = self.system.model
        narrow = {e.narrow for e in m.eyes}
        for name, cam in m.cameras.items():
            self.frustums[name] = sc.add_camera_frustum(
                f"/cameras/{name}", fov=cam.vfov_rad, aspect=cam.width / cam.height,
                scale=0.06 if name in narrow else 0.04, thickness=0.0015,
                color=(20, 90, 230) if name in narrow else (90, 90, 90))
        self._sync_compare_head()

    def _sync_compare_head(self) -> None:
        want = self.compare is not None
        if self.compare_head is not None and (not want or self.compare_head.urdf is not self.urdf):
            self.compare_head.remove()
            self.compare_head = None
        if want and self.compare_head is None:
            self.compare_head = HeadScene(self.server, self.urdf, "/compare_head", opacity=0.35,
                                          tint=(90, 140, 255))
        self.compare_links.visible = want

    def _joint_values(self, names: list[str], q: np.ndarray) -> dict[str, float]:
        out = dict(self.cfg.robot.locked)
        out.update({n: float(v) for n, v in zip(names, q, strict=False)})
        return out

    def update_scene(self) -> None:
        snap = self.snapshot
        if snap is None or snap.gen != self.gen:
            return
        m = self.system.model
        with self.server.atomic():
            if self.head is not None:
                self.head.pose(self._joint_values(m.joint_names, snap.sim_q))
            for name, (R, p) in snap.poses.items():
                f = self.frustums.get(name)
                if f is not None:
                    f.wxyz = vtf.SO3.from_matrix(R).wxyz
                    f.position = p
            pts = np.array([[snap.poses[e.narrow][1], tip] for e, tip in
                            zip(m.eyes, snap.tips, strict=True)])
            errs = self.narrow_errors(snap.uv)
            cols = np.array([[error_colour(e)] * 2 for e in errs], dtype=np.uint8)
            self.links.points = pts
            self.links.colors = cols
            self.target_ball.position = snap.r
            if snap.r_est is not None:
                self.estimate_ball.position = snap.r_est
            if self.playing is not None:
                self._sync_target(snap.r, quiet_gizmo=True)
            comp = self.compare
            if comp is not None and self.compare_head is not None and snap.compare_q is not None:
                cs, _ = comp
                cm = cs.model
                self.compare_head.pose(self._joint_values(cm.joint_names,
                                                          snap.compare_q[: cm.n_joints]))
                if snap.compare_links is not None:
                    self.compare_links.points = snap.compare_links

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

    # ================================================================== GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        self.status_md = gui.add_markdown("starting …")
        self.message_md = gui.add_markdown("")
        blank = np.zeros((RENDER_SIZE[1] * 2, RENDER_SIZE[0] * 2, 3), np.uint8)
        self.camera_image = gui.add_image(blank, label="cameras: wide (top), narrow (bottom)",
                                          format="jpeg", jpeg_quality=80)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Control"):
            self.mode_dd = gui.add_dropdown("Mode", MODES, initial_value=self.mode,
                                            hint="controller of the main (MuJoCo) head")
            self.compare_dd = gui.add_dropdown(
                "Compare", (COMPARE_OFF, *MODES), initial_value=COMPARE_OFF,
                hint="a second, translucent head (kinematic) driven by this mode")
            self.file_dd = gui.add_dropdown("Task file", self.files,
                                            initial_value=self._file_label())
            self.perception_dd = gui.add_dropdown(
                "Perception", PERCEPTION_MODES, initial_value=self.perception_mode,
                hint="how the controller learns the target (restarts the loop); rendered is "
                     "not real time on 2 cores")
            with gui.add_folder("Experiments"):
                self.play_buttons = {}
                for label, file in EXPERIMENTS.items():
                    self.play_buttons[file] = gui.add_button(label)
                self.reset_button = gui.add_button("Reset", color="red")
            with gui.add_folder("Target [m]"):
                self.target_in = gui.add_vector3(
                    "Target", tuple(self.snapshot_r()), min=tuple(WORKSPACE[:, 0]),
                    max=tuple(WORKSPACE[:, 1]), step=0.01,
                    hint="or drag the gizmo in the scene")
            with gui.add_folder("Nodding"):
                nod = self.system.tasks.nodding
                self.nod_dd = gui.add_dropdown("Nodding", NODDING_MODES, initial_value=nod.mode)
                self.nod_amp = gui.add_slider("Amplitude [rad]", 0.0, 0.7, 0.01,
                                              nod.amplitude_rad)
                self.nod_freq = gui.add_slider("Frequency [Hz]", 0.0, NOD_FREQ_MAX_HZ, 0.05,
                                               nod.frequency_hz)
            self.teleop_folder = gui.add_folder("Neck teleop [rad/s]")
        with tabs.add_tab("Tuning"):
            self.param_in = {}
            for (task, attr), rng in TUNABLE.items():
                label = f"{task}.{attr}"
                value = getattr(getattr(self.system.tasks, task), attr)
                if rng is None:
                    h = gui.add_checkbox(label, bool(value))
                else:
                    h = gui.add_number(label, float(value), min=rng[0], max=rng[1],
                                       step=1e-6 if attr == "weight" else 0.1)
                self.param_in[(task, attr)] = h
        with tabs.add_tab("Joints"):
            self.joints_folder = gui.add_folder("Joint angles vs limits [rad]")
        self.plot_panel = gui.add_panel()
        self.plot_tab = self.plot_panel.add_tab("Plots")
        with self.plot_tab:
            self._add_err_plot()
        self.plot_panel.dock_left()
        self.plot_panel.set_width(460)
        self.joint_plot: viser.GuiUplotHandle | None = None
        self._rebuild_robot_gui()
        self._wire_gui()

    def _add_err_plot(self) -> None:
        self.err_plot = self.server.gui.add_uplot(
            self._err_data(), series=(
                {"label": "t [s]"},
                {"label": "left px", "stroke": "#1f77b4", "width": 2},
                {"label": "right px", "stroke": "#d62728", "width": 2},
                {"label": "compare max px", "stroke": "#8c8cff", "width": 1, "dash": [4, 4]},
            ),
            title="narrow-camera pixel error [px]", aspect=2.0,
            scales={"x": {"time": False}, "y": {"range": [0, 40]}})

    def _file_label(self) -> str:
        p = self.tasks_path
        return p.name if p.parent == TASKS_DIR.resolve() else str(p)

    def _err_data(self) -> tuple[np.ndarray, ...]:
        P = self.plot
        if not P or len(P["t"]) < 2:
            return tuple(np.array([0.0, 1e-3]) for _ in range(4))
        return tuple(np.asarray(P[k], float) for k in
                     ("t", "err_left", "err_right", "err_compare"))

    def _joint_data(self) -> tuple[np.ndarray, ...]:
        P = self.plot
        names = self.system.model.joint_names
        t = np.asarray(P["t"], float) if P and len(P["t"]) >= 2 else np.array([0.0, 1e-3])
        ones = np.ones(len(t))
        out = [t, ones, -ones]
        for j in names:
            out.append(np.asarray(P[f"q:{j}"], float) if len(P["t"]) >= 2 else 0 * ones)
        return tuple(out)

    def _rebuild_robot_gui(self) -> None:
        """The parts of the GUI that depend on the robot: teleop sliders, joint displays."""
        gui = self.server.gui
        m = self.system.model
        for h in getattr(self, "teleop_sliders", []):
            h.remove()
        for h in getattr(self, "joint_sliders", {}).values():
            h.remove()
        if getattr(self, "teleop_stop", None) is not None:
            self.teleop_stop.remove()
        self.teleop_sliders = []
        tel = self.system.tasks.teleop
        with self.teleop_folder:
            for j, v in zip(tel.joints, tel.velocity_rad_s, strict=True):
                lim = self.teleop_limit(j)
                h = gui.add_slider(j, -lim, lim, 0.01, float(v),
                                   hint="null-space velocity (TeleopTask)")
                h.on_update(lambda _e: self._gui_call(
                    self.set_teleop, [s.value for s in self.teleop_sliders]))
                self.teleop_sliders.append(h)
            self.teleop_stop = gui.add_button("Stop teleop")
            self.teleop_stop.on_click(lambda _e: self._gui_call(
                self.set_teleop, np.zeros(len(self.system.tasks.teleop.joints))))
        self.joint_sliders = {}
        with self.joints_folder:
            for i, j in enumerate(m.joint_names):
                lo, hi = float(m.lower[i]), float(m.upper[i])
                self.joint_sliders[j] = gui.add_slider(
                    j, lo, hi, 0.001, float(np.clip(0.0, lo, hi)), disabled=True,
                    hint=f"limits [{lo:.3f}, {hi:.3f}] rad")
        if self.joint_plot is not None:
            self.joint_plot.remove()
        colours = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                   "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
        series = [{"label": "t [s]"},
                  {"label": "upper limit", "stroke": "#000000", "dash": [6, 4], "width": 1},
                  {"label": "lower limit", "stroke": "#000000", "dash": [6, 4], "width": 1}]
        series += [{"label": j, "stroke": colours[i % len(colours)], "width": 1.5}
                   for i, j in enumerate(m.joint_names)]
        with self.plot_tab:
            self.joint_plot = gui.add_uplot(
                self._joint_data(), series=tuple(series),  # type: ignore[arg-type]
                title="joint angles in their limits (−1 lower, +1 upper)", aspect=1.6,
                scales={"x": {"time": False}, "y": {"range": [-1.1, 1.1]}})

    def _rebuild_robot_views(self) -> None:
        self._rebuild_robot_scene()
        self._rebuild_robot_gui()

    def _gui_call(self, fn, *args) -> None:
        """Run a setter for a GUI event (on viser's thread pool). A refused value goes to the
        message line and the GUI shows the loop's actual settings again; nothing raises into
        viser, and nothing reaches the loop unless the setter accepted it."""
        if getattr(self._quiet, "on", False):
            return
        try:
            fn(*args)
        except Exception as exc:  # any bad input is refused, not raised
            known = isinstance(exc, QpGazeError | ValueError)
            self.message = f"rejected: {'' if known else type(exc).__name__ + ': '}{exc}"
            try:
                self._sync_gui()
            except Exception as exc2:
                print(f"qp_gaze demo: could not restore the GUI: {exc2!r}", file=sys.stderr)

    def _wire_gui(self) -> None:
        self.mode_dd.on_update(lambda _e: self._gui_call(self.set_mode, self.mode_dd.value))
        self.compare_dd.on_update(
            lambda _e: self._gui_call(self.set_compare, self.compare_dd.value))
        self.file_dd.on_update(lambda _e: self._gui_call(self.load_file, self.file_dd.value))
        self.perception_dd.on_update(
            lambda _e: self._gui_call(self.set_perception, self.perception_dd.value))
        for file, button in self.play_buttons.items():
            button.on_click(lambda _e, f=file: self._gui_call(self.play, f))
        self.reset_button.on_click(lambda _e: self._gui_call(self.reset))
        self.target_in.on_update(
            lambda _e: self._gui_call(self.set_target, self.target_in.value))
        # set_nodding reads None as "leave it": a None from the GUI must not mean that
        self.nod_dd.on_update(lambda _e: self._gui_call(lambda v: self.set_nodding(
            mode=_choice(v, NODDING_MODES, "nodding mode")), self.nod_dd.value))
        self.nod_amp.on_update(lambda _e: self._gui_call(lambda v: self.set_nodding(
            amplitude_rad=_real(v, "nodding amplitude")), self.nod_amp.value))
        self.nod_freq.on_update(lambda _e: self._gui_call(lambda v: self.set_nodding(
            frequency_hz=_real(v, "nodding frequency")), self.nod_freq.value))
        for (task, attr), h in self.param_in.items():
            h.on_update(lambda _e, t=task, a=attr, h=h: self._gui_call(
                self.set_param, t, a, h.value))

    def _assign(self, handle, value) -> None:
        """Assign a GUI value from the server without re-entering the setters."""
        self._quiet.on = True
        try:
            if type(handle.value) is not type(value):
                # not reachable from a client (viser casts what they send to the handle's
                # type), but repair it anyway: viser's setter casts to the current type
                handle._impl.value = value
            if handle.value != value:
                handle.value = value
        finally:
            self._quiet.on = False

    def _sync_target(self, p: np.ndarray, quiet_gizmo: bool = False) -> None:
        self._assign(self.target_in, tuple(round(float(x), 3) for x in p))
        try:  # a refused drag may have left anything in the gizmo (NaN, 2 numbers, text)
            g = np.asarray(self.gizmo.position)
            same = g.shape == (3,) and bool(np.allclose(g.astype(float), p, atol=1e-6))
        except (TypeError, ValueError):
            same = False
        if not same:
            if g.shape != (3,) or g.dtype.kind != "f":
                # viser keeps the array a client sent (np.array(message.position)) and writes
                # into it in place: a wrong length or text would make every assignment fail
                self.gizmo._impl.position = np.full(3, np.nan)
            self.gizmo.position = p  # a server-side assignment fires no gizmo callback

    def _sync_gui(self) -> None:
        """Show the loop's actual settings in the GUI (after a clamp, a load or a reset)."""
        if not hasattr(self, "mode_dd"):
            return
        tasks = self.system.tasks
        self._assign(self.mode_dd, self.mode)
        self._assign(self.compare_dd, self.compare_mode)
        self._assign(self.file_dd, self._file_label())
        self._assign(self.perception_dd, self.perception_mode)
        nod = tasks.nodding
        self._assign(self.nod_dd, nod.mode)
        self.nod_amp.max = max(self.nod_amplitude_max, 0.01)
        self._assign(self.nod_amp, round(float(nod.amplitude_rad), 3))
        self._assign(self.nod_freq, round(float(nod.frequency_hz), 3))
        for s, v in zip(self.teleop_sliders, tasks.teleop.velocity_rad_s, strict=False):
            self._assign(s, round(float(v), 3))
        for (task, attr), h in self.param_in.items():
            v = getattr(getattr(tasks, task), attr)
            self._assign(h, bool(v) if isinstance(v, bool) else float(v))
        self._sync_target(self.system.scenario.target(self.loop.t)[0])
        self.message_md.content = f"*{self.message}*" if self.message else ""

    # ------------------------------------------------------------------ periodic ui

    def status_text(self) -> str:
        snap = self.snapshot
        st = self.stats
        tick = np.median(st.tick_wall) * 1e3 if st.tick_wall else float("nan")
        p99 = np.percentile(st.tick_wall, 99) * 1e3 if st.tick_wall else float("nan")
        fps = self.camera_fps()
        errs = self.narrow_errors(snap.uv) if snap is not None else [float("nan")]
        err = " / ".join("—" if not math.isfinite(e) else f"{e:.1f}" for e in errs)
        play = f"playing **{self.playing}**" if self.playing else "target: **drag**"
        perc = f"{self.perception_mode}" + (f" ({snap.perception})" if snap and
                                             snap.perception else "")
        text = (f"**{self.mode}** · t {snap.t if snap else 0:.1f} s · tick {tick:.2f} ms "
                f"(p99 {p99:.2f}) · solver **{snap.status if snap else '—'}** · "
                f"RTF {self.real_time_factor():.2f} · cameras {fps:.1f} fps  \n"
                f"narrow error L/R {err} px · {play} · file {self._file_label()} · "
                f"perception {perc}")
        if self.compare is not None and snap is not None:
            text += (f"  \ncompare **{self.compare_mode}**: {snap.compare_status or '—'}, "
                     f"max error {snap.compare_err:.1f} px")
        if st.dropped_ticks:
            text += f"  \n{st.dropped_ticks} late ticks dropped (machine too slow)"
        if st.tick_errors:
            text += f"  \n{st.tick_errors} ticks failed, last: {st.last_tick_error}"
        return text

    def real_time_factor(self) -> float:
        """Simulated time over wall time, over the last RTF_WINDOW_S seconds."""
        r = list(self.stats.rtf)
        if len(r) < 2:
            return float("nan")
        now = r[-1][0]
        first = next((x for x in r if now - x[0] <= RTF_WINDOW_S), r[0])
        if now - first[0] < 0.2:
            return float("nan")
        return (r[-1][1] - first[1]) / (now - first[0])

    def camera_fps(self) -> float:
        f = list(self.stats.frames)
        if len(f) < 2:
            return 0.0
        if time.perf_counter() - f[-1] > 1.0:
            return 0.0
        return (len(f) - 1) / (f[-1] - f[0])

    def update_gui(self, plots: bool) -> None:
        snap = self.snapshot
        if snap is None or snap.gen != self.gen:
            return
        self.status_md.content = self.status_text()
        if not plots:
            return
        m = self.system.model
        for j, name in enumerate(m.joint_names):
            h = self.joint_sliders.get(name)
            if h is not None:
                h.value = float(np.clip(snap.q[j], h.min, h.max))
        self.err_plot.data = self._err_data()
        if self.joint_plot is not None:
            self.joint_plot.data = self._joint_data()

    # ================================================================== threads

    def start(self) -> None:
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(0.001)  # the control thread waits less for the GIL (default 5 ms)
        self._control_running = True
        targets = [self._control_thread, self._ui_thread]
        if self._render_enabled:
            targets.append(self._render_thread)
        for fn in targets:
            th = threading.Thread(target=self._guard(fn), name=fn.__name__.strip("_"),
                                  daemon=True)
            th.start()
            self._threads.append(th)

    def _guard(self, fn):
        def run() -> None:
            try:
                fn()
            except Exception as exc:  # keep the page up, say what died
                self.message = f"{fn.__name__} stopped: {type(exc).__name__}: {exc}"
                print(f"qp_gaze demo: {self.message}", file=sys.stderr)
                raise
        return run

    def stop(self) -> None:
        self.stop_event.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self._threads.clear()
        if hasattr(self, "_switch"):
            sys.setswitchinterval(self._switch)
        self.server.stop()
        if not self._control_running:
            with self.lock:
                for sim in self._retired:
                    sim.close()
                self._retired.clear()
                self.system.sim.close()

    def _control_thread(self) -> None:
        self._control_running = True
        try:
            self._control_loop()
        finally:
            with self.lock:
                for sim in [*self._retired, self.system.sim]:
                    sim.close()
                self._retired.clear()
                self._control_running = False

    def _control_loop(self) -> None:
        next_t = time.perf_counter()
        while not self.stop_event.is_set():
            while self._retired:
                self._retired.pop().close()
            try:
                self.tick()
            except Exception as exc:  # count it, keep the loop and the page up
                self.stats.tick_errors += 1
                self.stats.last_tick_error = f"{type(exc).__name__}: {exc}"
                if self.stats.tick_errors in (1, 10, 100) or self.stats.tick_errors % 1000 == 0:
                    print(f"qp_gaze demo: tick failed ({self.stats.tick_errors}): "
                          f"{self.stats.last_tick_error}", file=sys.stderr)
            self.stats.ticks += 1
            now = time.perf_counter()
            with self.lock:
                self.stats.rtf.append((now, self.loop.t))
                dt = self.loop.dt
            next_t += dt
            wait = next_t - time.perf_counter()
            if wait > 0:
                self.stop_event.wait(wait)
            elif -wait > MAX_LAG_S:
                self.stats.dropped_ticks += int(-wait / dt)
                next_t = time.perf_counter()

    def _ui_thread(self) -> None:
        i = 0
        period = 1.0 / UI_HZ
        errors = 0
        while not self.stop_event.wait(period):
            try:
                with self.scene_lock:
                    self.update_scene()
                    self.update_gui(plots=i % PLOT_EVERY == 0)
            except Exception as exc:  # a page that stops updating is worse: say it, go on
                errors += 1
                if errors in (1, 10, 100) or errors % 1000 == 0:
                    print(f"qp_gaze demo: ui update failed ({errors}): "
                          f"{type(exc).__name__}: {exc}", file=sys.stderr)
            i += 1

    def render_layout(self) -> list[list[str]]:
        """Rows of the camera mosaic: the wide cameras (if every eye has one) above the narrow
        ones; one column per eye, left eye on the left."""
        eyes = self.system.model.eyes
        rows = [[e.wide for e in eyes], [e.narrow for e in eyes]]
        return [r for r in rows if all(c is not None for c in r)]  # type: ignore[misc]

    def _render_setup(self) -> tuple:
        cfg, m = self.cfg, self.system.model
        n = m.n_joints
        kwargs = dict(mjcf_path=cfg.robot.mjcf, joint_names=m.joint_names, lower=m.lower[:n],
                      upper=m.upper[:n], physics_hz=cfg.sim.physics_hz,
                      control_hz=cfg.controller.rate_hz, locked=dict(cfg.robot.locked))
        layout = self.render_layout()
        cams = {c: m.cameras[c] for row in layout for c in row}
        return ("setup", kwargs, layout, cams, RENDER_SIZE)

    def _render_thread(self) -> None:
        """Feeds the render worker process (see render_worker.py) and shows its mosaics."""
        ctx = multiprocessing.get_context("spawn")
        conn, child = ctx.Pipe()
        proc = ctx.Process(target=render_worker.serve, args=(child,), daemon=True,
                           name="qp_gaze-render")
        proc.start()
        gen = -1
        period = 1.0 / RENDER_FPS
        next_t = time.perf_counter()
        try:
            while not self.stop_event.is_set():
                with self.lock:
                    if gen != self.gen:
                        conn.send(self._render_setup())
                        gen = self.gen
                    q, target = self.system.sim.q, self.system.sim.target
                conn.send(("frame", q, target))
                while not conn.poll(0.2):
                    if self.stop_event.is_set():
                        return
                    if not proc.is_alive():
                        raise RuntimeError(f"render worker exited ({proc.exitcode})")
                reply = conn.recv()
                if isinstance(reply, str):
                    self.message = f"render: {reply}"
                else:
                    self.camera_image.image = reply
                    self.stats.frames.append(time.perf_counter())
                next_t += period
                wait = next_t - time.perf_counter()
                if wait > 0:
                    self.stop_event.wait(wait)
                else:
                    next_t = time.perf_counter()
        finally:
            with contextlib.suppress(OSError, ValueError):
                conn.send(("stop",))
            proc.join(timeout=3.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=2.0)


# ====================================================================== command line


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="web/app.py", description="qp_gaze browser demo (viser)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free)")
    p.add_argument("--tasks", type=Path, default=DEFAULT_TASKS,
                   help="task file to start with (default tasks/default.yaml)")
    args = p.parse_args(argv)
    if not 0 <= args.port <= 65535:
        p.error(f"--port must be in 0..65535, got {args.port}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.host not in LOCAL_HOSTS:
        print(f"qp_gaze demo: warning: binding to {args.host}: anyone who can reach this "
              f"machine can open the demo and drive it (there is no authentication)",
              file=sys.stderr)
    try:
        demo = Demo(args.tasks, host=args.host, port=args.port, start=False)
    except QpGazeError as exc:
        print(f"qp_gaze demo: error: {exc}", file=sys.stderr)
        return 2
    # Ctrl-C (and SIGTERM) stop cleanly, even when a parent shell started us with SIGINT ignored
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, signal.default_int_handler)
    demo.start()
    print(f"qp_gaze demo: open {demo.url}  (Ctrl-C stops)", flush=True)
    try:
        while not demo.stop_event.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        # a second Ctrl-C (make forwards one, impatient users press twice) must not cut the
        # clean-up short: ignore it while stopping
        for sig in handlers:
            signal.signal(sig, signal.SIG_IGN)
        print("\nqp_gaze demo: stopping", flush=True)
        demo.stop()
        for sig, h in handlers.items():
            signal.signal(sig, h)
    return 0


if __name__ == "__main__":
    sys.exit(main())
