"""Gaze behaviour between perception and the controller: what to look at, saccades, blocking,
events — the part of a gaze controller a robot program talks to.

Every tick the loop asks :meth:`Behaviour.reference` for the point the controller should
foveate: the perceived target (``track``), or a point commanded in the world, at a pixel of a
camera, or at a stereo pixel pair (:mod:`.targets`); the saccade generator (:mod:`.saccades`)
then shapes a large jump of it into a minimum-jerk reference and tells the eye–head task
(:mod:`qp_gaze.tasks.eye_head`) to hold the neck while the eyes make it. After the command is
sent, :meth:`Behaviour.after` detects the events (:mod:`.events`). Joints are blocked and
released through the ``blocking`` task (hard q̇ = 0 bounds in the QP).

Python API (``loop = qp_gaze.Loop(qp_gaze.build(cfg))``, ``b = loop.behaviour``)::

    b.look_at_point([1.0, 0.3, 1.5])            # world [m]
    b.look_at_pixel("left_wide", (400, 260), depth_m=1.2)   # depth None: the current vergence
    b.look_at_stereo_pixels((400, 260), (380, 260))
    b.track()                                   # follow the perceived target again
    b.stabilise()                               # hold the point fixated now, IMU alone
    b.block("neck"); b.release()                # joints, "eyes", "neck"; release(): all
    b.subscribe(print)                          # called with every event dict
    done = loop.wait_motion_done(timeout_s=2.0) # ticks the loop until motion_done
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np

from qp_gaze.behaviour.events import EventDetector
from qp_gaze.behaviour.gaze_state import GazeState
from qp_gaze.behaviour.saccades import Saccades
from qp_gaze.behaviour.targets import pixel_point, stereo_point
from qp_gaze.config import Config, GazeCommand
from qp_gaze.errors import ConfigError
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskError, TaskSet
from qp_gaze.tasks.blocking import BlockingTask, expand
from qp_gaze.tasks.eye_head import NEVER, EyeHeadTask

Event = dict
__all__ = ["Behaviour", "Event", "GazeState", "Saccades", "check_commands"]


def check_commands(commands: list[GazeCommand], model: HeadModel, tasks: TaskSet,
                   source: str) -> None:
    """ConfigError for a command that names what the robot does not have (a camera, joints,
    a wide stereo pair, a blocking task), with its key path ``scenario.commands.<k>…``."""
    wides = [e.wide for e in model.eyes if e.wide is not None]
    blocking = any(isinstance(t, BlockingTask) for t in tasks)
    for k, c in enumerate(commands):
        key = f"scenario.commands.{k}"
        if c.look_at_pixel is not None and c.look_at_pixel.camera not in model.cameras:
            raise ConfigError(source, f"{key}.look_at_pixel.camera", f"unknown camera "
                              f"{c.look_at_pixel.camera!r}; cameras: {list(model.cameras)}")
        if c.look_at_stereo_pixels is not None and (len(model.eyes) != 2 or len(wides) != 2):
            raise ConfigError(source, f"{key}.look_at_stereo_pixels", "the robot has no wide "
                              "stereo pair (two eyes with a wide camera each)")
        for action in ("block", "release"):
            names = getattr(c, action)
            if names is None:
                continue
            if not blocking:
                raise ConfigError(source, f"{key}.{action}", "needs a task of kind "
                                  "'blocking' in tasks: (e.g. blocking: {joints: []})")
            try:
                expand(model, [] if names == ["all"] and action == "release" else names,
                       key=action)
            except TaskError as exc:
                raise ConfigError(source, f"{key}.{exc.key}", exc.message) from None


class Behaviour:
    """Args:
    cfg: the whole config (``saccades``, ``events``, ``scenario.commands``).
    model, tasks: the controller's.
    q: the loop's state array (read, never written): commands given between ticks are turned
        into world points with the head's pose at q.
    """

    def __init__(self, cfg: Config, model: HeadModel, tasks: TaskSet, q: np.ndarray) -> None:
        self.model, self.tasks, self._q = model, tasks, q
        eyes = model.eye_index
        v_eye = float(np.min(model.velocity_limit[eyes])) if len(eyes) else float(
            np.min(model.velocity_limit[:model.n_joints]))
        self.saccades = Saccades(cfg.saccades, v_eye, 1.0 / cfg.controller.rate_hz)
        self.detector = EventDetector(cfg.events, model)
        self.events: list[Event] = []
        self._read = 0
        self._subscribers: list[Callable[[Event], None]] = []
        self._script = list(cfg.scenario.commands)
        self._next = 0
        self.goal: np.ndarray | None = None  # a commanded point [m]; None: track perception
        self.stabilising = False  # hold the fixated point without vision (stabilise())
        self._eye_head = next((t for t in tasks if isinstance(t, EyeHeadTask)), None)
        self._blocking = next((t for t in tasks if isinstance(t, BlockingTask)), None)
        self._t = 0.0
        self._r_goal: np.ndarray | None = None
        self._gaze: GazeState | None = None
        self._sync_blocking()

    # ------------------------------------------------------------------ commands

    def look_at_point(self, point_m) -> np.ndarray:
        """Look at a world point [m] (held until the next command)."""
        p = np.asarray(point_m, float).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"look_at_point: a point needs three finite numbers [m], got "
                             f"{point_m!r}")
        return self._command(p, {"look_at_point_m": p.tolist()})

    def look_at_pixel(self, camera: str, uv_px, depth_m: float | None = None) -> np.ndarray:
        """Look at what ``camera`` sees now at pixel ``uv_px`` [px], ``depth_m`` along its
        optical axis (None: the depth the eyes converge at now). Returns the world point."""
        self.model.update(self._q)
        p = pixel_point(self.model, camera, uv_px, depth_m)
        return self._command(p, {"look_at_pixel": {"camera": camera, "uv_px": list(uv_px),
                                                   "depth_m": depth_m}})

    def look_at_stereo_pixels(self, left_px, right_px) -> np.ndarray:
        """Look at the point seen at ``left_px`` / ``right_px`` in the wide cameras now."""
        self.model.update(self._q)
        p = stereo_point(self.model, left_px, right_px)
        return self._command(p, {"look_at_stereo_pixels": {"left_px": list(left_px),
                                                           "right_px": list(right_px)}})

    def track(self) -> None:
        """Follow the perceived target again."""
        self.goal = None
        self.stabilising = False
        self.saccades.cancel()
        self.detector.restart(self._t)
        self._emit({"t": self._t, "event": "command", "track": True})

    def stabilise(self) -> None:
        """Hold the gaze on the point fixated now without vision: from the IMU alone on a
        moving base (:mod:`qp_gaze.perception.stabiliser`), still on a fixed one — until the
        next command (``track()`` follows the perceived target again)."""
        self.stabilising = True
        self.saccades.cancel()
        self.detector.restart(self._t)
        self._emit({"t": self._t, "event": "command", "stabilise": True})

    def block(self, joints: str | Iterable[str]) -> list[str]:
        """Hold ``joints`` (names, ``eyes``, ``neck``) still from the next tick; returns the
        joints newly blocked. Needs a ``blocking`` task in ``tasks:`` (tasks/default.yaml has
        one)."""
        new = self._blocker().block(self.model, joints)
        self._sync_blocking()
        if new:
            self._emit({"t": self._t, "event": "blocked", "joints": new})
        return new

    def release(self, joints: str | Iterable[str] | None = None) -> list[str]:
        """Free ``joints`` (None: all); returns the joints released."""
        freed = self._blocker().release(self.model, joints)
        self._sync_blocking()
        if freed:
            self._emit({"t": self._t, "event": "released", "joints": freed})
        return freed

    @property
    def blocked(self) -> list[str]:
        return self._blocking.blocked(self.model) if self._blocking is not None else []

    def subscribe(self, callback: Callable[[Event], None]) -> None:
        """Call ``callback(event)`` for every event from now on."""
        self._subscribers.append(callback)

    def new_events(self) -> Iterator[Event]:
        """The events since the last call."""
        while self._read < len(self.events):
            self._read += 1
            yield self.events[self._read - 1]

    @property
    def moving(self) -> bool:
        return self.detector.moving

    # ------------------------------------------------------------------ per tick

    def reference(self, t: float, q: np.ndarray, r: np.ndarray, rdot: np.ndarray,
                  status: str) -> tuple[np.ndarray, np.ndarray, str]:
        """(r, ṙ, status) for the controller at t from the perceived (r, ṙ, status): the
        commanded point if any (status ``commanded``), shaped by a saccade."""
        self._t = t
        while self._next < len(self._script) and self._script[self._next].t_s <= t + 1e-9:
            try:
                self._run(self._script[self._next])
            except ValueError as exc:  # e.g. stereo rays that do not meet: say so, go on
                self._emit({"t": t, "event": "command_failed", "index": self._next,
                            "error": str(exc)})
            self._next += 1
        if self.stabilising:  # the loop's stabiliser holds the fixated point
            self._r_goal = None
            return r, rdot, "stabilise"
        if self.goal is not None:
            r, rdot, status = self.goal, np.zeros(3), "commanded"
        self._r_goal = r
        # the saccades look at where the eyes looked at the end of the last tick (the
        # kinematics the controller computed then, see after): a tick old, no extra update
        gaze = self._gaze
        if gaze is None:
            gaze = self._gaze = GazeState.of(self.model, q)
        r_ref, rdot_ref, events = self.saccades.update(t, gaze, r, rdot, status != "lost")
        for name, details in events:
            if name == "saccade_onset" and self._eye_head is not None:
                sac = self.saccades.active
                self._eye_head.hold_neck(sac.t0, sac.t_end)
            self._emit({"t": t, "event": name, **details})
        return r_ref, rdot_ref, status

    def after(self, t: float, q: np.ndarray, qdot: np.ndarray, est_status: str,
              ctrl_status: str) -> None:
        """Detect the events of the tick at t (q the state, qdot the command sent); the model's
        kinematics are at q (the controller, or the return to rest, has just computed them)."""
        r = self._r_goal
        self._gaze = GazeState.of(self.model)
        err = self._gaze.error_deg(r) if r is not None else float("nan")
        for ev in self.detector.update(t, q, qdot, err, est_status, ctrl_status):
            self._emit(ev)

    # ------------------------------------------------------------------ internals

    def _command(self, p: np.ndarray, details: dict) -> np.ndarray:
        self.goal = p
        self.stabilising = False
        self.saccades.cancel()
        self.detector.restart(self._t)
        self._emit({"t": self._t, "event": "command", **details,
                    "point_m": [float(x) for x in p]})
        return p

    def _run(self, c: GazeCommand) -> None:
        a = c.action
        if a == "look_at_point_m":
            self.look_at_point(c.look_at_point_m)
        elif a == "look_at_pixel":
            px = c.look_at_pixel
            self.look_at_pixel(px.camera, px.uv_px, px.depth_m)
        elif a == "look_at_stereo_pixels":
            self.look_at_stereo_pixels(c.look_at_stereo_pixels.left_px,
                                       c.look_at_stereo_pixels.right_px)
        elif a == "track":
            self.track()
        elif a == "stabilise":
            self.stabilise()
        elif a == "block":
            self.block(c.block)
        else:
            self.release(None if c.release == ["all"] else c.release)

    def _blocker(self) -> BlockingTask:
        if self._blocking is None:
            raise ValueError("block/release need a task of kind 'blocking' in tasks: (e.g. "
                             "blocking: {joints: []})")
        return self._blocking

    def _sync_blocking(self) -> None:
        """Eyes blocked: no saccades (the eyes cannot make them); every neck joint blocked: no
        centring of the eyes (it could only pull the gaze off the target)."""
        blocked = set(self.blocked)
        m = self.model
        eyes_blocked = bool(blocked & set(m.eye_joints))
        self.saccades.suspended = eyes_blocked
        if eyes_blocked:
            self.saccades.cancel()
            if self._eye_head is not None:
                self._eye_head.hold_neck(NEVER, NEVER)
        if self._eye_head is not None:
            self._eye_head.centring = not (m.neck_joints and set(m.neck_joints) <= blocked)

    def _emit(self, ev: Event) -> None:
        self.events.append(ev)
        for cb in self._subscribers:
            cb(ev)
