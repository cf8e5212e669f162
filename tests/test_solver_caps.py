"""No solver call blocks the loop: every backend stops at its iteration cap, and a capped solve is
a counted fallback whose status says so.

``tests/data/proxsuite_blocking_states.npz`` holds the states (q, r, ṙ, t) of the first 168 ticks
of the fast-path fixture's ``all_tasks`` run (tests/test_fast_paths.py). Replayed in order to one
strict-priority proxsuite controller with proxsuite's caps as they were (4 000 outer × 1 500
inner iterations), the stage-2 solves of ticks ``blocking`` (151, 152, 153, 159, 163, 167) ran
6·10⁶ inner iterations each: 10–30 s per tick. The solver carries state from tick to tick
(replaying from tick 100 on does not show it), so the whole sequence is replayed. Since stage 2
weighs the gaze rows' near-null direction instead of imposing it (qp_gaze.controllers.qp,
WEAK_SIGMA) those ticks take ≤ 15 inner iterations, with the old caps too.

The tests assert iteration counts and statuses, never wall time; the times are a benchmark:
``python -m tests.test_solver_caps --bench`` prints the worst solve of each backend on these
states, with today's caps and (``--before``) with the caps as they were.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.controllers.backends import CAPPED
from qp_gaze.loop import Loop
from qp_gaze.system import build
from tests.conftest import KINEMATIC, TASKS, make_system
from tests.test_fast_paths import CASES, ROOT

STATES = Path(__file__).resolve().parent / "data" / "proxsuite_blocking_states.npz"


def _controller(solver: str, priority: str, overrides: tuple[str, ...] = (),
                case: str = "all_tasks"):
    path, case_overrides = CASES[case]
    cfg = load_config(ROOT / "tasks" / path, [*case_overrides, f"controller.qp.solver={solver}",
                                              f"controller.qp.priority={priority}", *overrides])
    return build(cfg, mode="qp", sim="kinematic").controller


def _states():
    with np.load(STATES) as f:
        return {k: f[k] for k in f.files}


def test_strict_proxsuite_solves_the_blocking_states_within_its_caps():
    """The blocking came from stage 2 imposing the converged gaze rows' near-null direction
    (σ ≈ 1e-8: qp_gaze.controllers.qp.WEAK_SIGMA); weighed instead, proxsuite solves every
    tick of the sequence in a few iterations (≤ 15 inner a solve, also with its old caps),
    far inside today's. A capped solve would be a counted fallback
    (test_every_backend_caps_its_iterations_and_the_loop_counts_it)."""
    st = _states()
    ctrl = _controller("proxsuite", "strict")
    outer = ctrl.settings.proxsuite_max_iter
    for k in range(len(st["t"])):
        q = st["q"][k].copy()
        res = ctrl.step(q, st["r"][k], st["rdot"][k], float(st["t"][k]))
        assert res.status == "solved", (k, res.status)
        for stage in (ctrl._stage1, ctrl._stage2):  # this tick's stage 2 (None: all pinned)
            info = stage._qp.results.info if stage is not None else None
            assert info is None or (info.iter_ext < outer and info.iter <= 30), (k, info.iter)
        # the command the loop gets: finite, inside the bounds its safety layer enforces
        lb, ub = ctrl.velocity_bounds(q)
        assert np.all(np.isfinite(res.qdot)) and np.all(res.qdot >= lb) and np.all(res.qdot <= ub)


VARIANTS = [("osqp", "soft"), ("daqp", "soft"), ("proxsuite", "soft"), ("boxqp", "soft"),
            ("osqp", "strict"), ("daqp", "strict"), ("proxsuite", "strict")]


@pytest.mark.parametrize(("solver", "priority"), VARIANTS, ids=[f"{s}-{p}" for s, p in VARIANTS])
def test_every_backend_caps_its_iterations_and_the_loop_counts_it(solver, priority):
    """A cap of one iteration (proxsuite: 1 × 1), every task, a target far to the side (bounds
    active): solves stop at it, their status says so, the loop counts them (fallback_reasons)
    and still sends finite commands inside the limits."""
    s = make_system(TASKS / "joint_limits.yaml", [
        *KINEMATIC, f"controller.qp.solver={solver}", f"controller.qp.priority={priority}",
        "controller.qp.max_iter=1", "controller.qp.proxsuite_max_iter=1",
        "controller.qp.proxsuite_max_iter_in=1", "tasks.nodding.mode=secondary",
        "scenario.kind=static", "scenario.position_m=[0.5,1.5,2.2]"], "qp")  # far off: saturates
    ctrl, results = s.controller, []
    step = ctrl.step

    def spy(*args):  # what the real controller returned to the loop
        results.append(step(*args))
        return results[-1]

    ctrl.step = spy
    loop = Loop(s)
    for _ in range(40):
        loop.tick()
    # proxsuite: ≤ outer·(inner + 1) inner iterations a solve, two solves in strict priority;
    # the others: max_iter is the budget of the tick (strict: both stages together)
    cap = 2 * (2 if priority == "strict" else 1) if solver == "proxsuite" else 1
    assert len(results) == 40 and max(r.iterations for r in results) <= cap
    capped = {st: n for st, n in loop.stats.fallback_reasons.items() if CAPPED in st}
    assert capped and sum(capped.values()) >= 5, loop.stats.fallback_reasons
    q, qdot = np.asarray(loop.log.q), np.asarray(loop.log.qdot)
    m = s.model
    assert np.all(np.isfinite(qdot)) and np.all(np.abs(qdot) <= m.velocity_limit + 1e-12)
    assert np.all(q >= m.lower - 1e-12) and np.all(q <= m.upper + 1e-12)


def test_strict_priority_spends_one_budget_a_tick():
    """``max_iter`` is one tick's budget across strict priority's solves — the stage-2 attempt
    with d = ẋ (at most half of it), stage 1 (what the attempt left), stage 2 (what both left):
    on hostile targets under the rate window with a cap of 200, no tick runs more, and a capped
    tick reports the whole budget (every iteration it ran, its attempt's too)."""
    from qp_gaze.bench import hostile_targets

    cap = 200
    s = make_system(TASKS / "joint_limits.yaml", [*KINEMATIC, "tasks.nodding.mode=secondary",
                                                   "controller.qp.priority=strict",
                                                   f"controller.qp.max_iter={cap}"], "qp")
    c, m = s.controller, s.model
    q = s.q0.copy()
    m.update(q)
    n_capped = 0
    for r, rdot in hostile_targets(m.tips()[:3], 400):
        res = c.step(q, r, rdot, 0.0)
        assert res.iterations <= cap, (res.iterations, res.status)
        if CAPPED in res.status:
            n_capped += 1
            assert res.iterations == cap, (res.iterations, res.status)
        c.set_last_command(res.qdot)
        q = np.clip(q + res.qdot * c.dt, m.lower, m.upper)
    assert n_capped >= 5


def _bench(before: bool) -> None:
    """The worst tick (CPU time, and wall time) of each backend over the fast-path fixture's two
    recorded runs (their hostile ticks included); ``before``: with the caps as they were
    (max_iter 4000; proxsuite 4000 outer × 1500 inner, on the blocking states only)."""
    from tests.test_fast_paths import FIXTURE
    from tests.test_fast_paths import _states as fixture_states

    with np.load(FIXTURE) as f:
        ref = dict(f)
    for solver, priority in (("proxsuite", "strict"), ("proxsuite", "soft"), ("osqp", "strict"),
                             ("osqp", "soft"), ("daqp", "strict"), ("daqp", "soft"),
                             ("boxqp", "soft")):
        worst = (0.0, 0.0, "", "")
        for case in sorted(CASES):
            st = fixture_states(ref, case)
            if before and solver == "proxsuite" and priority == "strict":
                if case != "all_tasks":
                    continue
                st = _states()  # a minute per blocking tick: those are enough
            extra = ("controller.qp.max_iter=4000",) if before else ()
            ctrl = _controller(solver, priority, extra, case)
            if before and solver == "proxsuite":  # its caps before: max_iter outer, 1500 inner
                for b in (ctrl._stage1, *ctrl._stage2s.values()):
                    b._qp.settings.max_iter, b._qp.settings.max_iter_in = 4000, 1500
            for k in range(len(st["t"])):
                w, c = time.perf_counter(), time.thread_time()
                res = ctrl.step(st["q"][k].copy(), st["r"][k], st["rdot"][k], float(st["t"][k]))
                w, c = time.perf_counter() - w, time.thread_time() - c
                if k and c > worst[1]:
                    worst = (w, c, f"{case} tick {k}", res.status)
        print(f"{solver:9s} {priority:6s} worst {worst[1] * 1e3:9.2f} ms CPU "
              f"({worst[0] * 1e3:9.2f} ms wall), {worst[2]}: {worst[3][:80]}", flush=True)


if __name__ == "__main__":
    if "--bench" in sys.argv:
        _bench("--before" in sys.argv)
