"""``qp-gaze soak``: hours of simulated time per controller, to find what breaks rarely.

Each controller (qp, pinv, placo) runs the MuJoCo closed loop with nodding as a secondary task,
projected wide-stereo perception with pixel noise, and a seeded random target that hops every
``hop_s`` seconds: mostly to reachable points in front (0.3–4 m), and also behind the head,
inside it (Gaussian, σ 3 cm, around the eyes' midpoint), 100 m away, or 2 m in one tick. The loop
keeps only counters (no log), so memory is constant by construction unless something leaks. What
each column measures:

- NaN: non-finite commands from the controller (replaced by 0) plus non-finite measured q — 0.
- sent past a limit: entries of the array handed to ``sim.step`` (after the safety layer and the
  disturbance, if any) that would put q + q̇·dt beyond a position limit by > 1e-9 — must be 0;
  the tests check the same on what the sim and MuJoCo's ctrl/act actually get (a spy), as this
  counter is computed by the loop itself.
- asked past a limit: entries of the controller's *raw* answer (its solver's, before the
  controller's own clipping: ``ControlResult.raw_qdot``) that would put q + q̇·dt beyond a position
  limit by > 1e-6 (the solvers' tolerance): 0 means the QP's or placo's own constraints held;
  pinv has none, so its count is what the safety layer had to clip.
- rate-limited: command entries the safety layer's rate window changed (inside every other bound
  but more than a·dt from the last command sent: see :mod:`qp_gaze.kernels.safety`).
- max measured overshoot: the largest excess of a *measured* joint (MuJoCo's) beyond its limit —
  the servo's, not the command's.
- fallbacks, lost ticks: solver fallbacks sent, ticks spent returning to rest (target lost).
- memory growth: of the process after warm-up (must stay < 10 MB).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from qp_gaze.config import load_config
from qp_gaze.controllers import MODES
from qp_gaze.loop import Loop
from qp_gaze.resources import TASKS
from qp_gaze.system import build

MB = 1024.0 * 1024.0


def rss_mb() -> float:
    """Resident memory of this process [MB]."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / MB


def random_waypoints(rng: np.random.Generator, ahead: np.ndarray, duration_s: float,
                     hop_s: float) -> tuple[list[list[float]], list[float]]:
    """A hostile random target path for a waypoints scenario: every ``hop_s`` the target moves
    (over a quarter hop, or in one 10 ms tick for a jump) to a new point and stays there."""
    eye = ahead - np.array([1.0, 0.0, 0.0])
    points, times = [list(ahead)], [0.0]
    t = 0.0
    while t < duration_s:
        kind = rng.choice(["front", "behind", "inside", "far", "jump"],
                          p=[0.6, 0.12, 0.1, 0.1, 0.08])
        if kind == "front":
            d = rng.uniform(0.3, 4.0)
            az, el = rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6)
            p = eye + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        elif kind == "behind":
            p = eye + rng.uniform([-3.0, -1.0, -1.0], [-0.3, 1.0, 1.0])
        elif kind == "inside":
            p = eye + rng.normal(0.0, 0.03, 3)
        elif kind == "far":
            v = rng.normal(size=3)
            p = eye + 100.0 * v / np.linalg.norm(v)
        else:  # 2 m in one control tick
            v = rng.normal(size=3)
            p = np.asarray(points[-1]) + 2.0 * v / np.linalg.norm(v)
        move = 0.01 if kind == "jump" else 0.25 * hop_s
        times.append(t + move)
        points.append([float(x) for x in p])
        t += hop_s
        times.append(t)
        points.append([float(x) for x in p])
    return points, times


def soak_one(mode: str, sim_s: float, seed: int = 0, hop_s: float = 2.0,
             noise_px: float = 0.5) -> dict[str, Any]:
    cfg = load_config(TASKS / "nodding.yaml", [
        "sim.kind=mujoco", "perception.mode=projected", f"perception.pixel_noise_px={noise_px}",
        "tasks.nodding.mode=secondary", "tasks.joint_limits.enabled=true",
        f"run.duration_s={sim_s}", "run.settle_s=0", f"run.seed={seed}"])
    system = build(cfg, mode=mode)
    m = system.model
    m.update(system.q0)
    ahead = m.tips().reshape(-1, 3).mean(axis=0)  # the virtual tips at rest: 1 m ahead
    pts, times = random_waypoints(np.random.default_rng(seed), ahead, sim_s, hop_s)
    sc = system.scenario
    sc.kind, sc.points_m, sc.times_s = "waypoints", np.asarray(pts), np.asarray(times)
    loop = Loop(system, keep_log=False)
    ticks = round(sim_s / loop.dt)
    warm = max(1, ticks // 20)
    start = time.perf_counter()
    nan_q = 0
    for k in range(ticks):
        loop.tick()
        nan_q += not np.all(np.isfinite(loop.q))
        if k == warm:
            rss_warm = rss_mb()
    wall = time.perf_counter() - start
    st = loop.stats
    system.sim.close()
    return {
        "mode": mode, "sim_s": sim_s, "ticks": st.ticks, "wall_s": wall,
        "real_time_factor": sim_s / wall,
        "nan": st.nonfinite_commands + nan_q,
        "nonfinite_estimates": st.nonfinite_estimates,
        "asked_beyond_limits": st.limit_violations,
        "sent_beyond_limits": st.sent_beyond_limits,
        "rate_limited": st.rate_limited,
        "max_measured_overshoot_rad": st.max_overshoot,
        "solver_fallbacks": st.fallbacks,
        "fallback_reasons": st.fallback_reasons,
        "lost_ticks": st.lost_ticks,
        "memory_growth_mb": rss_mb() - rss_warm,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="qp-gaze soak", description=__doc__.splitlines()[0])
    p.add_argument("--hours", type=float, default=1.0, help="simulated hours per controller")
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args(argv)
    if not 0 < args.hours <= 1000:
        print("qp-gaze soak: error: --hours must be in (0, 1000]", file=sys.stderr)
        return 2
    results = []
    for mode in args.modes:
        r = soak_one(mode, args.hours * 3600.0, seed=args.seed)
        results.append(r)
        print(json.dumps(r), flush=True)
    ok = all(r["nan"] == 0 and r["sent_beyond_limits"] == 0 and r["memory_growth_mb"] < 10
             for r in results)
    print("| mode | sim [h] | RTF | NaN | sent past a limit | asked past a limit | rate-limited | "
          "max measured overshoot [rad] | fallbacks | lost ticks | memory growth [MB] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['mode']} | {r['sim_s'] / 3600:.3g} | {r['real_time_factor']:.1f} | "
              f"{r['nan']} | {r['sent_beyond_limits']} | {r['asked_beyond_limits']} | "
              f"{r['rate_limited']} | "
              f"{r['max_measured_overshoot_rad']:.2g} | {r['solver_fallbacks']} | "
              f"{r['lost_ticks']} | {r['memory_growth_mb']:.1f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0 if ok else 1
