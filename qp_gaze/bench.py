"""``qp-gaze bench``: the control tick of every controller, and of placo itself, on one problem.

One process, one run: the nodding scenario (nodding as a secondary task) with the head-pitch
limit tightened to ±0.2 rad and the target on the joint-limit experiment's vertical sinusoid, so
the limit is active during part of the run. The run's states (q, r, ṙ, t) are recorded once (qp,
soft, OSQP, closed loop) and replayed to every variant, so all of them solve the same problems.
A tick is everything from (q, r, ṙ, t) to the next q: kinematics, tasks, building and solving,
q + q̇·dt. The variants are interleaved in blocks of 50 ticks (rotating order), so that a busy
machine slows them alike; each is warmed up first.

Variants: the kinematics floor (pinocchio FK + the two tip Jacobians), pinv, qp on OSQP / DAQP /
proxsuite, our placo mode, and **placo itself**: its KinematicsSolver on the same augmented URDF
with the same tasks (two position tasks, the nodding and posture joints tasks, joint and velocity
limits on), ``update_kinematics`` + ``solve(True)`` per tick, with as little Python around it as
placo allows.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from qp_gaze.config import load_config
from qp_gaze.controllers.backends import CAPPED as CAPPED_MARK
from qp_gaze.errors import ConfigError
from qp_gaze.resources import TASKS
from qp_gaze.system import build

TASK_FILE = TASKS / "nodding.yaml"
OVERRIDES = [
    "sim.kind=kinematic", "perception.mode=truth", "tasks.nodding.mode=secondary",
    "limits.position_rad.head_pitch=[-0.2,0.2]", "scenario.kind=sinusoid",
    "scenario.position_m=[1.095,0.0,1.62]", "scenario.amplitude_m=[0.0,0.0,1.0]",
    "scenario.frequency_hz=0.1",
]
VIOLATION_TOL = 1e-9
QP_SOLVERS = ("osqp", "daqp", "proxsuite", "boxqp")
EXTRA: list[str] = []  # --set overrides of this run, after OVERRIDES (placo itself ignores them)


def _cfg(extra: list[str] = ()):
    return load_config(TASK_FILE, [*OVERRIDES, *EXTRA, *extra])


def record_states(ticks: int) -> dict[str, np.ndarray]:
    """The closed-loop run of qp (soft, OSQP) whose states every variant replays."""
    s = build(_cfg(), mode="qp", sim="kinematic")
    m, dt = s.model, s.controller.dt
    q = s.q0.copy()
    out = {"q": np.empty((ticks, m.nq)), "r": np.empty((ticks, 3)),
           "rdot": np.empty((ticks, 3)), "t": np.empty(ticks)}
    for k in range(ticks):
        t = k * dt
        r, rdot = s.scenario.target(t)
        out["q"][k], out["r"][k], out["rdot"][k], out["t"][k] = q, r, rdot, t
        q = np.clip(q + s.controller.step(q, r, rdot, t).qdot * dt, m.lower, m.upper)
    return out


class _Variant:
    """One thing to time: ``tick(q, r, ṙ, t) → (next q, solved?)``."""

    def __init__(self, name: str, tick, reset=None, lower=None, upper=None) -> None:
        self.name, self.tick, self._reset = name, tick, reset
        self.lower, self.upper = lower, upper
        self.times: list[float] = []
        self.failures = 0
        self.violations = 0

    def reset(self) -> None:
        if self._reset is not None:
            self._reset()


def _controller_variant(name: str, mode: str, extra: list[str] = ()) -> _Variant:
    s = build(_cfg(list(extra)), mode=mode, sim="kinematic")
    ctrl, dt = s.controller, s.controller.dt

    def tick(q, r, rdot, t):
        res = ctrl.step(q, r, rdot, t)
        return q + res.qdot * dt, res.status == "solved"

    return _Variant(name, tick, ctrl.reset, s.model.lower, s.model.upper)


def _floor_variant() -> _Variant:
    m = build(_cfg(), mode="pinv", sim="kinematic").model

    def tick(q, r, rdot, t):
        m.update(q)
        m.tips_and_jacobian()
        return None, True

    return _Variant("kinematics floor (FK + 2 tip Jacobians)", tick)


def _chain_variant() -> _Variant:
    """The same kinematics in the compiled kernel the soft QP tick uses."""
    c = build(_cfg(), mode="qp", sim="kinematic").controller
    chain = c._tick.chain
    x, J = np.empty_like(c._tick.x), np.empty_like(c._tick.J)

    def tick(q, r, rdot, t):
        chain.tips_jacobian(q, x, J)
        return None, True

    return _Variant("  same, compiled (qp_gaze.kernels.chain)", tick)


def _placo_peer() -> _Variant:
    """placo's KinematicsSolver on the augmented URDF, the same tasks and limits."""
    import placo

    cfg = _cfg()
    s = build(cfg, mode="pinv", sim="kinematic")
    m, tasks, dt = s.model, s.tasks, 1.0 / cfg.controller.rate_hz
    robot = placo.RobotWrapper("", placo.Flags.ignore_collisions, m.urdf_text)
    for name, value in m.locked.items():
        robot.set_joint(name, value)
    for i, name in enumerate(m.names):
        robot.set_joint_limits(name, float(m.lower[i]), float(m.upper[i]))
        robot.set_velocity_limit(name, float(m.velocity_limit[i]))
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(True)
    for name in m.locked:
        solver.mask_dof(name)
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(True)
    solver.dt = dt
    solver.problem.regularization = cfg.controller.qp.damping
    tips = []
    for eye in m.eyes:
        task = solver.add_position_task(eye.tip_frame, np.zeros(3))
        task.configure(f"gaze_{eye.name}", "soft", tasks.gaze.weight)
        tips.append((eye.tip_frame, task))
    nod = tasks.nodding
    nod_task = solver.add_joints_task()
    nod_task.configure("nodding", "soft", nod.weight)
    post = tasks.posture
    post_task = solver.add_joints_task()
    post_task.configure("posture", "soft", post.weight)
    offsets = np.array([robot.get_joint_offset(n) for n in m.names])
    i_nod = m.index(nod.joint)
    n = m.n_joints
    head = m.joint_names
    rest = m.rest[:n]
    kp, kn, amp, omega = tasks.gaze.kp, nod.kn, nod.amplitude_rad, 2 * math.pi * nod.frequency_hz

    def tick(q, r, rdot, t):
        qf = robot.state.q
        qf[offsets] = q
        robot.state.q = qf
        robot.update_kinematics()
        for frame, task in tips:
            x = robot.get_T_world_frame(frame)[:3, 3]
            task.target_world = x + dt * (rdot + kp * (r - x))
        qn = q[i_nod]
        nod_task.set_joint(nod.joint, qn + dt * kn * (amp * math.sin(omega * t) - qn))
        post_task.set_joints(dict(zip(head, (q[:n] + dt * post.gain * (rest - q[:n])).tolist(),
                                      strict=True)))
        try:
            solver.solve(True)
        except RuntimeError:
            return q.copy(), False
        return robot.state.q[offsets], True

    return _Variant("placo itself (KinematicsSolver)", tick, None, m.lower, m.upper)


def run_variants(variants: list[_Variant], states: dict[str, np.ndarray], warmup: int,
                 block: int = 50) -> None:
    """Warm up each variant on the first ticks, reset it, then replay all states, interleaved
    in blocks of ``block`` ticks (every variant runs block k before any runs block k + 1; the
    order rotates), so that load on the machine hits all variants alike while each block runs
    with warm caches."""
    n = len(states["t"])
    rows = [(states["q"][k], states["r"][k], states["rdot"][k], float(states["t"][k]))
            for k in range(n)]
    for v in variants:
        for row in rows[:warmup]:
            v.tick(row[0].copy(), *row[1:])
        v.reset()
    clock = time.perf_counter
    nv = len(variants)
    for b, start in enumerate(range(0, n, block)):
        for j in range(nv):
            v = variants[(b + j) % nv]
            times, tick = v.times, v.tick
            for q, r, rdot, t in rows[start:start + block]:
                qk = q.copy()
                t0 = clock()
                q_next, ok = tick(qk, r, rdot, t)
                times.append(clock() - t0)
                if not ok:
                    v.failures += 1
                if v.lower is not None and q_next is not None and (
                        np.any(q_next < v.lower - VIOLATION_TOL)
                        or np.any(q_next > v.upper + VIOLATION_TOL)):
                    v.violations += 1


def sections(states: dict[str, np.ndarray], solver: str, warmup: int) -> dict[str, float]:
    """Median µs per section of the qp (soft) tick on ``solver``: the compiled kinematics alone,
    the compiled assembly (kinematics, tasks, H, g, bounds), the solve (for boxqp and OSQP's C
    path, which solve inside the compiled call: assembly-and-solve minus the assembly; else the
    backend call, and for OSQP through pybind the update + solve inside it), and the rest of the
    tick (step's bookkeeping, clipping, result, q + q̇·dt)."""
    s = build(_cfg([f"controller.qp.solver={solver}"]), mode="qp", sim="kinematic")
    c, dt = s.controller, s.controller.dt
    k = c._tick
    clock = time.perf_counter
    inner: list[float] = []
    ext = getattr(c._stage1, "_ext", None)
    if ext is not None:  # time the pybind calls into OSQP inside the backend call

        class _Timed:
            def __getattr__(self, name):
                return getattr(ext, name)

            def update_data_vec(self, *a):
                t0 = clock()
                ext.update_data_vec(*a)
                inner.append(clock() - t0)

            def update_data_mat(self, **kw):
                t0 = clock()
                ext.update_data_mat(**kw)
                inner[-1] += clock() - t0

            def solve(self):
                t0 = clock()
                ext.solve()
                inner[-1] += clock() - t0

        c._stage1._ext = _Timed()
    keys = ("kinematics (compiled)", "assembly (kinematics, tasks, H, g, bounds)",
            "solver call", "tick")
    out: dict[str, list[float]] = {key: [] for key in keys}
    for i in range(len(states["t"])):
        if i == warmup:
            for v in (*out.values(), inner):
                v.clear()
        q = states["q"][i].copy()
        r, rdot, t = states["r"][i], states["rdot"][i], float(states["t"][i])
        t0 = clock()
        k.chain.tips_jacobian(q, k.x, k.J)
        t1 = clock()
        k.assemble(q, r, rdot, t)
        t2 = clock()
        if c._stage1 is None:  # compiled assembly-and-solve: minus the assembly, the solve
            if c._osqp_c is not None:
                k.solve_osqp(q, r, rdot, t, c._osqp_c)
            else:
                k.solve(q, r, rdot, t, c.settings.max_iter)
            t3 = clock()
            t3 -= t2 - t1
        else:
            with contextlib.suppress(Exception):  # a failure is timed like a solve
                c._stage1.solve(k.H, k.g, k.lb, k.ub)
            t3 = clock()
        n_inner = len(inner)
        t4 = clock()
        _ = q + c.step(q, r, rdot, t).qdot * dt
        t5 = clock()
        del inner[n_inner:]  # keep one timing per tick: the section's own call
        for key, d in zip(keys, (t1 - t0, t2 - t1, t3 - t2, t5 - t4), strict=True):
            out[key].append(d)
    res = {key: float(np.median(v)) * 1e6 for key, v in out.items()}
    if inner:
        res["  of which OSQP's update + solve (pybind)"] = float(np.median(inner)) * 1e6
    res["overhead (step, result, clip, integration)"] = max(
        0.0, res["tick"] - res["assembly (kinematics, tasks, H, g, bounds)"]
        - res["solver call"])
    return res


HOSTILE_TASKS = TASKS / "joint_limits.yaml"
HOSTILE_OVERRIDES = ["sim.kind=kinematic", "perception.mode=truth", "tasks.nodding.mode=secondary",
                     "controller.qp.priority=strict"]
STRICT_SOLVERS = ("osqp", "daqp", "proxsuite")


def hostile_targets(eye: np.ndarray, ticks: int, seed: int = 4):
    """Hostile targets (r, ṙ), a new one every tick, in turn in front, behind the head,
    inside it and 100 m away (also tests/test_controllers.py's limit test)."""
    rng = np.random.default_rng(seed)
    for k in range(ticks):
        kind = k % 4
        if kind == 0:
            r = eye + rng.uniform([0.3, -1, -1], [4, 1, 1])
        elif kind == 1:
            r = eye + rng.uniform([-3, -1, -1], [-0.3, 1, 1])
        elif kind == 2:
            r = eye + rng.normal(0, 0.03, 3)
        else:
            r = eye + 100.0 * rng.normal(size=3)
        yield r, rng.normal(0, 0.5, 3)


def strict_worst(ticks: int, solver: str, window: bool) -> dict:
    """The worst strict-priority tick on hostile targets: joint_limits.yaml (its tightened
    head-pitch limit) with nodding as a secondary task, kinematic, q integrated and clipped as
    the loop does; ``window``: the command fed back (``set_last_command``) as the loop does, so
    that the rate window is part of the bounds (else the controller is stepped alone, as the
    limit test does). One warm-up pass of the same sequence first (numba's first calls), then a
    fresh controller. CPU time is this thread's (``time.thread_time``: what other processes'
    load hides least); a tick in which Python's garbage collector ran is reported apart (its
    pause is the collector's, not the solver's)."""
    import gc

    cfg = load_config(HOSTILE_TASKS, [*HOSTILE_OVERRIDES, f"controller.qp.solver={solver}",
                                      *EXTRA])
    collecting = [0.0, 0.0]  # start, longest pause this tick

    def on_gc(phase, _info):
        if phase == "start":
            collecting[0] = time.thread_time()
        else:
            collecting[1] = max(collecting[1], time.thread_time() - collecting[0])

    out = {}
    for timed_pass in (False, True):
        s = build(cfg, mode="qp", sim="kinematic")
        c, m, dt = s.controller, s.model, s.controller.dt
        q = s.q0.copy()
        m.update(q)
        eye = m.tips()[:3]
        cpu, iters, status, paused = [], [], [], []
        gc.callbacks.append(on_gc)
        try:
            for r, rdot in hostile_targets(eye, ticks):
                collecting[1] = 0.0
                t0 = time.thread_time()
                res = c.step(q, r, rdot, 0.0)
                cpu.append(time.thread_time() - t0)
                paused.append(collecting[1])
                iters.append(res.iterations)
                status.append(res.status)
                if window:
                    c.set_last_command(res.qdot)
                q = np.clip(q + res.qdot * dt, m.lower, m.upper)
        finally:
            gc.callbacks.remove(on_gc)
        if not timed_pass:
            continue
        cpu_a, pause_a = np.array(cpu), np.array(paused)
        clean = np.flatnonzero(pause_a == 0.0)
        k = int(clean[np.argmax(cpu_a[clean])])
        out = {"solver": solver, "window": window, "ticks": ticks,
               "worst_cpu_ms": float(cpu_a[k]) * 1e3, "worst_iterations": iters[k],
               "worst_status": status[k], "p999_cpu_ms": float(np.quantile(cpu_a, 0.999)) * 1e3,
               "ticks_at_cap": int(sum(CAPPED_MARK in st for st in status)),
               "fallbacks": c.fallbacks, "stage2_skipped": c.stage2_skipped,
               "max_iter": c.settings.max_iter,
               "gc_ticks": int(np.count_nonzero(pause_a)),
               "worst_gc_tick_cpu_ms": float(cpu_a[pause_a > 0].max() * 1e3) if
               np.any(pause_a) else 0.0}
    return out


def strict_table(rows: list[dict]) -> str:
    lines = ["| strict priority, hostile targets | worst tick CPU [ms] | its iterations | its "
             "status | p99.9 [ms] | capped ticks | fallbacks | stage 2 skipped | ticks with "
             "a GC pause (worst) [ms] |", "|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        how = "loop (rate window)" if r["window"] else "stepped alone"
        lines.append(f"| qp · {r['solver']}, {how}, {r['ticks']} ticks, cap {r['max_iter']} | "
                     f"{r['worst_cpu_ms']:.2f} | {r['worst_iterations']} | "
                     f"{r['worst_status'][:60]} | {r['p999_cpu_ms']:.2f} | {r['ticks_at_cap']} | "
                     f"{r['fallbacks']} | {r['stage2_skipped']} | {r['gc_ticks']} "
                     f"({r['worst_gc_tick_cpu_ms']:.1f}) |")
    return "\n".join(lines)


def machine() -> dict[str, str]:
    import osqp

    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpu": cpu,
            "cores": str(len(__import__("os").sched_getaffinity(0))),
            "numpy": np.__version__, "osqp": osqp.__version__}
    from importlib.metadata import PackageNotFoundError, version

    for mod, dist in (("daqp", "daqp"), ("proxsuite", "proxsuite"), ("placo", "placo"),
                      ("pinocchio", "pin")):
        try:
            info[mod] = version(dist)
        except PackageNotFoundError:
            info[mod] = "missing"
    return info


def benchmark(ticks: int = 3000, warmup: int = 300, overrides: list[str] = ()) -> dict:
    EXTRA[:] = list(overrides)
    states = record_states(ticks)
    variants = [_floor_variant(), _chain_variant(), _controller_variant("pinv", "pinv")]
    variants += [_controller_variant(f"qp · {s}", "qp", [f"controller.qp.solver={s}"])
                 for s in QP_SOLVERS]
    variants += [_controller_variant(f"qp · {s}, strict", "qp", [
        f"controller.qp.solver={s}", "controller.qp.priority=strict"]) for s in STRICT_SOLVERS]
    variants.append(_controller_variant("placo mode (ours)", "placo"))
    peer = _placo_peer()
    variants.append(peer)
    run_variants(variants, states, warmup)
    ref = float(np.median(peer.times)) * 1e6
    rows = []
    for v in variants:
        med = float(np.median(v.times)) * 1e6
        rows.append({"variant": v.name, "median_us": med,
                     "p99_us": float(np.percentile(v.times, 99)) * 1e6,
                     "ratio_to_placo": med / ref,
                     "failures": v.failures if v.lower is not None else None,
                     "violations": v.violations if v.lower is not None else None})
    model = build(_cfg(), mode="pinv", sim="kinematic").model
    i = model.index("head_pitch")
    q_pitch = states["q"][:, i]
    # the braking bound stops a joint its stop margin inside a limit: count the ticks there
    stop = model.stop_margin[i] + 1e-3
    at_limit = int(np.sum((q_pitch > model.upper[i] - stop) | (q_pitch < model.lower[i] + stop)))
    return {"ticks": ticks, "warmup": warmup, "scenario": {"file": str(TASK_FILE.name),
                                                          "overrides": [*OVERRIDES, *EXTRA]},
            "ticks_with_head_pitch_within_1mrad_of_its_stop": at_limit,
            "machine": machine(), "results": rows,
            "sections_us": {f"qp · {sv}": sections(states, sv, warmup) for sv in QP_SOLVERS},
            "strict_worst": [strict_worst(ticks, sv, window) for sv in STRICT_SOLVERS
                             for window in (True, False)]}


def table(report: dict) -> str:
    lines = ["| variant | median [µs] | p99 [µs] | × placo | failures | violations |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in report["results"]:
        f = "–" if r["failures"] is None else str(r["failures"])
        v = "–" if r["violations"] is None else str(r["violations"])
        lines.append(f"| {r['variant']} | {r['median_us']:.1f} | {r['p99_us']:.1f} | "
                     f"{r['ratio_to_placo']:.2f} | {f} | {v} |")
    return "\n".join(lines)


def sections_table(report: dict) -> str:
    sec = report["sections_us"]
    keys = list(next(iter(sec.values())))
    names = list(sec)
    lines = ["| section [µs, median] | " + " | ".join(names) + " |",
             "|---|" + "---:|" * len(names)]
    for k in keys:
        lines.append(f"| {k} | " + " | ".join(
            f"{sec[n][k]:.1f}" if k in sec[n] else "–" for n in names) + " |")
    return "\n".join(lines)


LOOP_CASES = {
    "projected perception": ["perception.mode=projected"],
    "rendered wide stereo, 60 Hz, 640×480": ["perception.mode=rendered"],
}
_LOOP_CHILD = """
import json, os, resource, sys, time
from qp_gaze.config import load_config
from qp_gaze.errors import ConfigError
from qp_gaze.loop import Loop
from qp_gaze.system import build
cfg = load_config(sys.argv[1], sys.argv[4:])
def vm_hwm_mb(pid):  # a live process's peak resident memory [MB] (Linux)
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return 0.0
walls, cpus, worker = [], [], 0.0
for _ in range(int(sys.argv[3])):  # repeats, each a fresh system from the same file
    loop = Loop(build(cfg), keep_log=False)
    ticks = round(float(sys.argv[2]) / loop.dt)
    loop.tick()  # warm-up, untimed: numba compiles the OSQP kernel on its first call (≈ 0.6 s)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(ticks):
        loop.tick()
    walls.append(time.perf_counter() - start)
    cpus.append(time.process_time() - cpu)  # this process's CPU time: what other load hides
    w = loop.s.perception._worker  # the render worker process, if any
    if w is not None and w.alive:
        worker = max(worker, vm_hwm_mb(w.pid))
    loop.s.perception.close()
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
walls.sort()
cpus.sort()
print(json.dumps({"sim_s": ticks * loop.dt, "wall_s": walls[len(walls) // 2], "walls_s": walls,
                  "cpu_s": cpus[len(cpus) // 2], "peak_rss_mb": peak,
                  "worker_peak_rss_mb": worker}))
"""


LOOP_REPEATS = {"projected perception": 5, "rendered wide stereo, 60 Hz, 640×480": 3}

_SECTIONS_CHILD = """
import json, os, sys, time
os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np
import qp_gaze.loop as loop_module
from qp_gaze.config import load_config
from qp_gaze.loop import Loop
from qp_gaze.system import build
cfg = load_config(sys.argv[1], sys.argv[3:])
clock = time.perf_counter
loop = Loop(build(cfg), keep_log=False)
s = loop.s
acc, nested = {}, [0.0]
def timed(key, f):  # exclusive time: a timed call inside another is not counted twice
    def wrapper(*a, **k):
        outer, nested[0] = nested[0], 0.0
        t0 = clock()
        out = f(*a, **k)
        dt = clock() - t0
        acc[key].append(dt - nested[0])
        nested[0] = outer + dt
        return out
    acc[key] = []
    return wrapper
s.scenario.target = timed("scenario", s.scenario.target)
s.sim.set_target = timed("sim.set_target", s.sim.set_target)
s.perception.observe = timed("perception frame", s.perception.observe)
s.perception.estimate = timed("perception.estimate", s.perception.estimate)
s.controller.step = timed("controller.step", s.controller.step)
b = loop.behaviour
b.reference = timed("behaviour.reference", b.reference)
b.after = timed("behaviour.after (gaze state, events)", b.after)
loop_module.safety_layer = timed("safety layer", loop_module.safety_layer)
s.sim.step = timed("sim.step", s.sim.step)
loop.tick()  # warm-up (numba, OSQP)
ticks = round(float(sys.argv[2]) / loop.dt)
for v in acc.values():
    v.clear()
per_tick = []
for _ in range(ticks):
    t0 = clock()
    loop.tick()
    per_tick.append(clock() - t0)
# per tick: the median call times the calls per tick (robust to a busy machine's hiccups)
out = {k: {"per_tick_us": float(np.median(v)) * 1e6 * len(v) / ticks,
           "median_per_call_us": float(np.median(v)) * 1e6, "calls": len(v)}
       for k, v in acc.items()}
total = float(np.median(per_tick)) * 1e6
out["loop bookkeeping (the rest)"] = {"per_tick_us": total - sum(
    x["per_tick_us"] for x in out.values()), "median_per_call_us": float("nan"), "calls": ticks}
out["tick (instrumented)"] = {"per_tick_us": total, "median_per_call_us":
                              float(np.median(per_tick)) * 1e6, "calls": ticks}
print(json.dumps(out))
"""


def loop_sections(sim_s: float = 10.0) -> dict[str, dict[str, float]]:
    """Where a tick of the projected-perception closed loop goes, in a fresh process: each
    part's median time per call [µs] and that times its calls per tick (the perception frame
    runs at 60 Hz of the 100 Hz ticks; the estimate is read every tick and once per frame),
    exclusive of the timed parts it calls (the behaviour layer's reference and after — gaze
    state, events — too); the tick's median; the rest is the loop's own bookkeeping. Every part
    is timed (≈ 0.3 µs of timing each)."""
    import subprocess

    args = [sys.executable, "-c", _SECTIONS_CHILD, str(TASK_FILE), str(sim_s), "sim.kind=mujoco",
            "tasks.nodding.mode=secondary", *LOOP_CASES["projected perception"]]
    res = subprocess.run(args, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def loop_sections_table(sections: dict[str, dict[str, float]]) -> str:
    lines = ["| projected closed loop, per control tick | per tick [µs] | median per call "
             "[µs] | calls |", "|---|---:|---:|---:|"]
    for k, v in sections.items():
        med = v["median_per_call_us"]
        lines.append(f"| {k} | {v['per_tick_us']:.1f} | "
                     f"{'–' if med != med else f'{med:.1f}'} | {v['calls']} |")
    return "\n".join(lines)


def loop_throughput(sim_s: float = 10.0) -> dict[str, dict[str, float]]:
    """Real-time factor and peak memory of the nodding experiment in the MuJoCo closed loop,
    each case in a fresh process (so the peak memory is its own): the median of a few runs of
    ``sim_s`` (one run of the projected case lasts ≈ 0.1 s, where one scheduler hiccup is a few
    per cent)."""
    import subprocess

    out = {}
    for name, extra in LOOP_CASES.items():
        args = [sys.executable, "-c", _LOOP_CHILD, str(TASK_FILE), str(sim_s),
                str(LOOP_REPEATS[name]), "sim.kind=mujoco", "tasks.nodding.mode=secondary",
                *extra]
        res = subprocess.run(args, capture_output=True, text=True, check=True)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        r["real_time_factor"] = r["sim_s"] / r["wall_s"]
        r["cpu_real_time_factor"] = r["sim_s"] / r["cpu_s"]
        out[name] = r
    return out


def loop_table(loops: dict[str, dict[str, float]]) -> str:
    """The loops' table: the real-time factor on the wall clock, and on this process's CPU
    time (sim time / process_time: what another process's load on a shared machine does not
    slow down as much; a render worker's own CPU time is not in it)."""
    lines = ["| closed loop, 10 s of nodding in MuJoCo | real-time factor (median) "
             "| on CPU time | peak memory [MB] | render worker peak [MB] |",
             "|---|---:|---:|---:|---:|"]
    for k, v in loops.items():
        worker = f"{v['worker_peak_rss_mb']:.0f}" if v.get("worker_peak_rss_mb") else "–"
        lines.append(f"| {k} | {v['real_time_factor']:.2f} | {v['cpu_real_time_factor']:.2f} "
                     f"| {v['peak_rss_mb']:.0f} | {worker} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="qp-gaze bench", description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=3000, help="control ticks per variant")
    p.add_argument("--no-loop", action="store_true", help="skip the closed-loop throughput")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write results")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a YAML key for every variant but placo itself (which keeps "
                        "the nodding and posture tasks), e.g. tasks.eye_centring.weight=0.05")
    args = p.parse_args(argv)
    if args.ticks < 10:
        p.error("--ticks must be at least 10")
    try:
        report = benchmark(args.ticks, warmup=min(300, args.ticks // 5),
                           overrides=args.overrides)
    except ConfigError as exc:
        print(f"qp-gaze: error: {exc}", file=sys.stderr)
        return 2
    m = report["machine"]
    at_limit = report["ticks_with_head_pitch_within_1mrad_of_its_stop"]
    print(f"{report['ticks']} ticks per variant, tasks/nodding.yaml with the head-pitch limit "
          f"±0.2 rad and the vertical sinusoid ({at_limit} ticks at its stop, the stop margin "
          "inside the limit)"
          + (f", --set {' '.join(args.overrides)}" if args.overrides else ""))
    print(f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}, "
          f"numpy {m['numpy']}, osqp {m['osqp']}, daqp {m['daqp']}, proxsuite {m['proxsuite']}, "
          f"placo {m['placo']}, pinocchio {m['pinocchio']}\n")
    print(table(report))
    print()
    print(sections_table(report))
    print()
    print(strict_table(report["strict_worst"]))
    if not args.no_loop:
        report["loop"] = loop_throughput()
        print()
        print(loop_table(report["loop"]))
        report["loop_sections_us"] = loop_sections()
        print()
        print(loop_sections_table(report["loop_sections_us"]))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
