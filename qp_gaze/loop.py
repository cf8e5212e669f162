"""The control loop at the controller rate, and its log.

Per tick k (t = k·dt): the scenario moves the true target; at the vision rate perception takes
a frame (``truth`` mode: every tick) and gives the controller its estimate r̂, ṙ̂; the controller
turns q = [q_head, l] into q̇ — or, once perception has lost the target for longer than it may
hold and predict, the head returns to its rest pose; a safety layer clips every command into
the velocity, position and braking bounds (:mod:`qp_gaze.kernels.safety`, whatever the
controller asked — the stats count what its solver asked past a limit, before any clipping of
the controller's own: ``ControlResult.raw_qdot``); nodding as a *disturbance* then overrides the
nodding joint's velocity behind the controller's back, inside the same bounds; the sim
integrates the head joints, the loop the virtual lengths (they are the controller's own state).
Each row of the log holds the state at t and the command sent at t (the disturbance's included),
and the stats count the entries of that very array past a limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from qp_gaze.behaviour import Behaviour
from qp_gaze.camera import project
from qp_gaze.controllers import ControlResult
from qp_gaze.kernels.safety import count_beyond, count_outside, safety_layer
from qp_gaze.perception.imu import Imu
from qp_gaze.perception.stabiliser import Stabiliser
from qp_gaze.system import System

VIOLATION_TOL = 1e-9  # [rad or m] a command sent beyond a limit by more than this is a violation
# [rad/s or m/s] a solver's raw answer outside its bounds (speed, position, braking to the stop
# margin) by more than this counts as asked past them: the QP solvers meet their bounds to their
# tolerance (eps_abs 1e-7), the exact ones (boxqp, daqp) to round-off
ASKED_TOL = 1e-6


@njit(cache=True)
def _all_finite(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether every entry of a and b is finite (one call instead of four numpy ones)."""
    ok = True
    for x in a:
        ok &= math.isfinite(x)
    for x in b:
        ok &= math.isfinite(x)
    return ok


@njit(cache=True)
def _integrate_lengths(q: np.ndarray, qdot: np.ndarray, n: int, dt: float, lower: np.ndarray,
                       upper: np.ndarray) -> None:
    """q[n:] ← min(max(q[n:] + q̇[n:]·dt, lower[n:]), upper[n:]): the virtual lengths, the
    loop's own state (q̇ is finite: the safety layer's output)."""
    for i in range(n, q.shape[0]):
        q[i] = min(max(q[i] + qdot[i] * dt, lower[i]), upper[i])


@dataclass
class RunLog:
    joint_names: list[str]
    cameras: list[str]
    t: list[float] = field(default_factory=list)
    r: list[np.ndarray] = field(default_factory=list)
    r_est: list[np.ndarray] = field(default_factory=list)
    perception: list[str] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    qdot: list[np.ndarray] = field(default_factory=list)
    uv: list[np.ndarray] = field(default_factory=list)  # (n_cameras, 2) per tick
    tip_error_m: list[float] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    violations: list[int] = field(default_factory=list)
    segment_t0: list[float] = field(default_factory=list)
    segment: list[int] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in
                ("t", "r", "r_est", "q", "qdot", "uv", "tip_error_m", "tick_s", "violations",
                 "segment_t0", "segment")}


@dataclass
class LoopStats:
    """Counters kept every tick, with or without the full log (for long soaks)."""

    ticks: int = 0
    # entries of the controller's raw answer (its solver's, before any clipping:
    # ControlResult.raw_qdot) outside the speed, position and braking bounds by > ASKED_TOL
    limit_violations: int = 0
    # entries of q + q̇·dt past a limit by > VIOLATION_TOL in the array given to the sim (the
    # disturbance's override included; must be 0)
    sent_beyond_limits: int = 0
    nonfinite_commands: int = 0  # ticks whose controller output had NaN/inf (replaced by 0)
    nonfinite_estimates: int = 0  # ticks whose target estimate had NaN/inf (last one held)
    fallbacks: int = 0  # ticks the controller sent its safe fallback
    lost_ticks: int = 0  # ticks spent returning to rest (target lost)
    max_overshoot: float = 0.0  # largest measured q beyond a limit [rad or m]
    # entries of the command the safety layer's rate window changed (inside every other bound,
    # but more than a·dt from the last command sent)
    rate_limited: int = 0
    fallback_reasons: dict[str, int] = field(default_factory=dict)  # status → ticks


class Loop:
    """Runs a :class:`System` tick by tick. ``q`` always holds [q_head, l_virtual].

    ``keep_log=False`` keeps only :attr:`stats` (constant memory, for soaks).
    """

    def __init__(self, system: System, keep_log: bool = True) -> None:
        self.s = system
        self.keep_log = keep_log
        self.stats = LoopStats()
        # Before any finite estimate, "the last one" is the point the eyes look at in the rest
        # pose, so a NaN from the start keeps the head at rest.
        self._last_r = system.perception.rest_point.copy()
        self.dt = 1.0 / system.cfg.controller.rate_hz
        self.q = system.q0.copy()
        self.k = 0
        m = system.model
        self.cameras = list(m.cameras)
        self.log = RunLog(m.names, self.cameras)
        nod = system.tasks.get("nodding")  # the task named nodding drives the disturbance
        self._nod_index = m.index(nod.joint) if nod is not None else -1
        self._vision_dt = 1.0 / system.cfg.perception.rate_hz
        self._next_vision = 0.0
        self.estimate = None  # the perception's latest Estimate
        self._lb, self._ub = np.empty(m.nq), np.empty(m.nq)  # this tick's bounds on q̇
        self._lb0, self._ub0 = np.empty(m.nq), np.empty(m.nq)  # … without the rate window
        self._qdot = np.zeros(m.nq)  # this tick's command; the last one sent between ticks
        true_intr = getattr(system.sim, "camera_intrinsics", None)  # MuJoCo: what it renders
        self._true_intrinsics = {c: true_intr(c) if true_intr is not None else m.cameras[c]
                                 for c in self.cameras}
        # a moving base: the IMU on it feeds the VOR, the base pose maps the world into the
        # model's (base) frame
        self.imu = (Imu.from_config(system.cfg.imu, seed=system.cfg.run.seed)
                    if getattr(system.sim, "base_moving", False) else None)
        self.imu_reading = None
        self._prev_twist: np.ndarray | None = None
        imu_cfg = system.cfg.imu  # the twist's lead [ticks]: half a tick (the held command's
        # middle), plus the IMU's latency where the loop compensates it
        self._lead = 0.5 + (imu_cfg.latency_s / self.dt if imu_cfg.compensate_latency else 0.0)
        # no visual target (asked, or lost on a moving base): the last fixated point, held
        # from the IMU alone
        self.stabiliser = Stabiliser(hold_on_loss=self.imu is not None)
        self._no_twist = np.zeros(6)
        # what to look at, saccades, blocking, events (the Python API: loop.behaviour)
        self.behaviour = Behaviour(system.cfg, m, system.tasks, self.q)
        system.perception.prepare(system.sim)  # rendered: start the parallel render worker

    @property
    def t(self) -> float:
        return self.k * self.dt

    def tick(self) -> None:
        s, m, n, t = self.s, self.s.model, self.s.model.n_joints, self.t
        r, rdot = s.scenario.target(t)
        s.sim.set_target(r)
        self._place_occluder(r, t)
        p = s.perception
        frames = getattr(s.sim, "frames", None)
        if frames is not None and p.mode == "rendered":
            # a robot across a process boundary stamps its own images: each stereo pair is
            # observed at its time, with the head's configuration then (qp_gaze.ros2.client)
            for f in frames():
                p.observe(f.t, f.q, f, r, rdot)
        elif p.mode == "truth" or t >= self._next_vision - 1e-9:
            p.observe(t, self.q, s.sim, r, rdot)
            while self._next_vision <= t + 1e-9:
                self._next_vision += self._vision_dt
        est = self.estimate = p.estimate(t)
        r_hat, rdot_hat = est.r, est.rdot
        r_model = r  # the true target in the model's frame (the base frame)
        if self.imu is not None:
            # perception (truth) sees the world; the controller works in the base frame
            R_wb, p_wb = s.sim.base_pose()
            r_model = R_wb.T @ (r - p_wb)
            r_hat, rdot_hat = R_wb.T @ (r_hat - p_wb), R_wb.T @ rdot_hat
            self.imu.push(t, s.sim.imu_raw())
            self.imu_reading = self.imu.read(t)
            tw = self.imu_reading.twist
            # the command is held over the tick [t, t + dt]: feed forward the twist expected
            # at its middle (extrapolated from the last two readings; with compensate_latency
            # also over the IMU's latency)
            prev = self._prev_twist if self._prev_twist is not None else tw
            self._prev_twist = tw
            s.controller.set_base_twist(tw + self._lead * (tw - prev))
        if _all_finite(r_hat, rdot_hat):
            self._last_r = r_hat
        else:  # never hand NaN to a controller: hold the last finite estimate
            self.stats.nonfinite_estimates += 1
            r_hat, rdot_hat = self._last_r, np.zeros(3)
        r_ref, rdot_ref, status = self.behaviour.reference(t, self.q, r_hat, rdot_hat,
                                                           est.status)
        r_ref, rdot_ref, status = self.stabiliser.reference(
            status, r_ref, rdot_ref,
            self.imu_reading.twist if self.imu is not None else self._no_twist, self.dt)
        if status == "lost":
            res = self._return_to_rest()
            self.stats.lost_ticks += 1
        else:
            res = s.controller.step(self.q, r_ref, rdot_ref, t)
        if res.status.startswith("fallback"):
            self.stats.fallbacks += 1
            reasons = self.stats.fallback_reasons
            reasons[res.status] = reasons.get(res.status, 0) + 1
        # Safety layer, whatever the controller: never send a joint past its position or
        # velocity limit (the paper's pinv has no limits; here it stops at them); a
        # non-finite command becomes zeros. It counts what the command asked beyond a limit.
        lb, ub, qdot = self._lb, self._ub, self._qdot  # qdot: this tick's command (copied
        # wherever it is kept)
        finite, overshoot, rate_limited = safety_layer(  # the controllers' bounds
            self.q, np.asarray(res.qdot, float), m.lower, m.upper, m.velocity_limit,
            m.deceleration_limit, m.servo_lag, m.stop_margin, self.dt, n, qdot, lb, ub, qdot)
        asked = np.asarray(res.asked, float)
        violations = (count_outside(self.q, asked, m.lower, m.upper, m.velocity_limit,
                                    m.deceleration_limit, m.servo_lag, m.stop_margin, self.dt,
                                    ASKED_TOL, self._lb0, self._ub0)
                      if _all_finite(asked, asked) else 0)
        if not finite:
            self.stats.nonfinite_commands += 1
        # its next bounds: the same rate window, around its own command (a disturbance is
        # behind its back: it is not told what the disturbance did)
        s.controller.set_last_command(qdot)
        nod = s.tasks.get("nodding")
        if nod is not None and nod.mode == "disturbance":
            i = self._nod_index
            # the disturbance drives that joint, not the controller's command: no servo
            # follows the latter, so no window on it (NaN)
            s.controller.last_command[i] = math.nan
            # the disturbance obeys the same safety layer (it drives a real joint)
            qdot[i] = min(max(nod.velocity(self.q[i], t), lb[i]), ub[i])
        self.stats.limit_violations += violations
        self.stats.sent_beyond_limits += self._beyond_limits(qdot)
        self.stats.max_overshoot = max(self.stats.max_overshoot, overshoot)
        self.stats.rate_limited += rate_limited
        self.stats.ticks += 1
        self.behaviour.after(t, self.q, qdot, est.status, res.status)
        if self.keep_log:
            uv = self._ground_truth_pixels(r)
            tip_err = max(float(np.linalg.norm(m.tip_position(e) - r_model))
                          for e in range(len(m.eyes)))
            self._record(t, r, qdot, uv, tip_err, res.status, res.solve_time_s, violations)
            self.log.r_est.append(np.array(r_hat, float))
            self.log.perception.append(est.status)

        self.q[:n] = s.sim.step(qdot[:n], self.dt)  # the sim copies it
        _integrate_lengths(self.q, qdot, n, self.dt, m.lower, m.upper)
        # a robot across a process boundary may have moved on by more than one tick (the
        # controller fell behind, or held): the loop's clock then follows the robot's
        self.k = max(self.k + 1, getattr(s.sim, "tick_index", 0))

    def _beyond_limits(self, qdot: np.ndarray) -> int:
        """Entries of q + q̇·dt beyond a limit by more than VIOLATION_TOL — or, for a joint
        already beyond one (a servo overshoot, a disturbance), any further out than it is:
        pulling it back at the speed limit is not a violation."""
        m = self.s.model
        return count_beyond(self.q, np.asarray(qdot, float), m.lower, m.upper, self.dt,
                            VIOLATION_TOL)

    def _place_occluder(self, r: np.ndarray, t: float) -> None:
        """During the scenario's occlusion window, stand the occluder halfway between the wide
        cameras and the target; park it otherwise."""
        sim, sc = self.s.sim, self.s.scenario
        if not sc.occlusion_s or not getattr(sim, "has_occluder", False):
            return
        if sc.occluded(t):
            sim.occlude(r, self.s.perception.cameras or self.cameras)
        else:
            sim.set_occluder(None)

    def _return_to_rest(self) -> ControlResult:
        """Target lost: every head joint back to rest at the posture gain (1/s if the posture
        gain is 0), inside the bounds."""
        start = time.perf_counter()
        s, m, n = self.s, self.s.model, self.s.model.n_joints
        qdot = np.zeros(m.nq)
        posture = s.tasks.get("posture")
        gain = (posture.gain if posture is not None else 0.0) or 1.0
        qdot[:n] = gain * (m.rest[:n] - self.q[:n])
        lb, ub = s.controller.velocity_bounds(self.q)
        m.update(self.q)
        return ControlResult(np.clip(qdot, lb, ub), "lost: returning to rest", 0,
                             time.perf_counter() - start, raw_qdot=qdot)

    def _ground_truth_pixels(self, r: np.ndarray) -> np.ndarray:
        """The target's pixel in every camera, from the *simulated* head: MuJoCo's own camera
        poses and intrinsics when the sim has them, else the model (which the controller just
        updated at q)."""
        m = self.s.model
        pose = getattr(self.s.sim, "camera_pose", None)
        if pose is None:
            return np.array([m.project(c, r) for c in self.cameras])
        intr = self._true_intrinsics
        return np.array([project(intr[c], *pose(c), r) for c in self.cameras])

    def _record(self, t, r, qdot, uv, tip_err, status, tick_s, violations) -> None:
        L = self.log
        L.t.append(t)
        L.r.append(r.copy())
        L.q.append(self.q.copy())
        L.qdot.append(qdot.copy())
        L.uv.append(uv)
        L.tip_error_m.append(tip_err)
        L.status.append(status)
        L.tick_s.append(tick_s)
        L.violations.append(violations)
        L.segment_t0.append(self.s.scenario.segment_start(t))
        L.segment.append(self.s.scenario.segment(t))

    def wait_motion_done(self, timeout_s: float) -> bool:
        """Tick until the motion under way is done (a ``motion_done`` event) or ``timeout_s``
        of loop time has passed; True if done. Ticks at least once (a command given just
        before is seen first)."""
        b = self.behaviour
        end = self.k + max(1, math.floor(timeout_s / self.dt + 1e-9))
        self.tick()
        while b.moving and self.k < end:
            self.tick()
        return not b.moving

    def run(self, duration_s: float | None = None, progress: bool = False,
            label: str | None = None) -> RunLog:
        duration = self.s.cfg.run.duration_s if duration_s is None else duration_s
        ticks = math.floor(duration / self.dt + 1e-9)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=ticks, unit="tick", desc=label or self.s.controller.name,
                       leave=False)
        end = self.k + ticks
        while self.k < end:
            k = self.k
            self.tick()
            if bar is not None:
                bar.update(min(self.k, end) - k)
        if bar is not None:
            bar.close()
        return self.log
