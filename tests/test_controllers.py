"""The three controllers on one problem: agreement, hard limits, strict priority, convergence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qp_gaze.bench import hostile_targets
from qp_gaze.controllers.qp import WEAK_SIGMA
from qp_gaze.loop import Loop
from qp_gaze.tasks import TickState
from tests.conftest import KINEMATIC, TASKS, make_system

SOLVERS = ["osqp", "daqp", "proxsuite"]


def _random_state(model, rng, margin=0.3):
    q = model.random_configuration(rng, margin=margin)
    r = np.array([1.0, 0.0, 1.6]) + rng.normal(0.0, 0.3, 3)
    return q, r


def _sigma_min(ctrl, q, r):
    """σ_min of JW^(-1/2), the gaze rows at (q, r)."""
    ctrl.model.update(q)
    gaze = ctrl.tasks.primary_rows(ctrl.model, TickState(q, r, np.zeros(3), 0.0))
    return float(np.linalg.svd(gaze.A / np.sqrt(ctrl.W), compute_uv=False)[-1])


def _strict_closed_form(ctrl, q, r, lam):
    """Strict priority's q̇ without secondary tasks or active bounds (ṙ = 0): with
    JW^(-1/2) = Σ σᵢuᵢvᵢᵀ, q̇ = W^(-1/2)·Σ f(σᵢ)·vᵢ·uᵢᵀẋ, f(σ) = 1/σ on the strong directions
    (σ > WEAK_SIGMA: exact) and w_g·σ/(w_g·σ² + λ) on the weak ones (weighed in stage 2)."""
    ctrl.model.update(q)
    gaze = ctrl.tasks.primary_rows(ctrl.model, TickState(q, r, np.zeros(3), 0.0))
    w_is = 1.0 / np.sqrt(ctrl.W)
    U, S, Vt = np.linalg.svd(gaze.A * w_is, full_matrices=False)
    w = gaze.weight
    f = np.where(S > WEAK_SIGMA, 1.0 / S, w * S / (w * S**2 + lam))
    return w_is * (Vt.T @ (f * (U.T @ gaze.b)))


def _unsaturated(ctrl, q, qdot):
    lb, ub = ctrl.velocity_bounds(q)
    return np.all(qdot > lb + 0.1 * np.abs(lb)) and np.all(qdot < ub - 0.1 * np.abs(ub))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("priority", ["soft", "strict"])
def test_qp_equals_pinv_when_unconstrained(solver, priority):
    """Equal weights (W given to both), no secondary tasks, no active bound:
    strict = J#ẋ exactly, but along the weak directions of JW^(-1/2) (σ ≤ WEAK_SIGMA), which it
    weighs as the gaze task: there it is damped least squares with λ/w_g (_strict_closed_form);
    soft = damped least squares with λ_pinv² = λ_qp."""
    lam = 1e-4 if priority == "strict" else 1e-3
    common = ["tasks.posture.weight=0", "tasks.gaze.kp=1", f"controller.qp.damping={lam}",
              "controller.qp.eps_abs=1e-9", f"controller.qp.priority={priority}",
              f"controller.qp.solver={solver}",
              "controller.joint_weights={neck_yaw: 3.0, left_eye_pan: 0.5}"]
    pinv = (["controller.pinv.singular_threshold=0"] if priority == "strict" else
            ["controller.pinv.singular_threshold=1e9", f"controller.pinv.damping={lam**0.5}"])
    qp = make_system(overrides=common, mode="qp").controller
    pv = make_system(overrides=common + pinv, mode="pinv").controller
    rng = np.random.default_rng(3)
    compared = weak = 0
    for _ in range(60):
        q, r = _random_state(qp.model, rng)
        a = qp.step(q, r, np.zeros(3), 0.0)
        expected = pv.step(q, r, np.zeros(3), 0.0).qdot
        is_weak = priority == "strict" and _sigma_min(qp, q, r) <= WEAK_SIGMA
        if is_weak:
            expected = _strict_closed_form(qp, q, r, lam)
        if not _unsaturated(qp, q, expected):
            continue
        compared += 1
        weak += is_weak
        assert a.ok
        assert np.max(np.abs(a.qdot - expected)) < 1e-6
    assert compared >= 40 and (priority == "soft" or weak >= 3), (compared, weak)


@pytest.mark.parametrize("solver,priority,ticks,window", [
    ("osqp", "soft", 10_000, False), ("osqp", "strict", 10_000, False),
    ("osqp", "strict", 2_000, True), ("daqp", "soft", 2_000, False),
    ("proxsuite", "soft", 2_000, False), ("daqp", "strict", 2_000, False),
])
def test_qp_never_leaves_the_limits(solver, priority, ticks, window):
    """A new random target every tick — in front, behind, inside the head, 100 m away — and
    the experiment's tightened head-pitch limit: no command ever crosses a limit, and the
    solvers give up (fallbacks) on at most 1 % of the ticks. ``window``: the command fed back
    as the loop does (the rate window in the bounds); strict priority's stage 2 then gets a
    gaze optimum pinned to the bounds almost every tick, and must not give up on it (stage 2
    skipped on ≤ 1 % of the ticks: 23 % when it crawled along that face to its cap)."""
    s = make_system(TASKS / "joint_limits.yaml", [*KINEMATIC, f"controller.qp.solver={solver}",
                                                   f"controller.qp.priority={priority}",
                                                   "tasks.nodding.mode=secondary"], mode="qp")
    loop = Loop(s)
    m = s.model
    # in turn in front, behind the head, inside it and 100 m away (the bench's hostile set)
    for r, rdot in hostile_targets(m.tips()[:3], ticks):
        q = loop.q.copy()
        res = s.controller.step(q, r, rdot, loop.t)
        lb, ub = s.controller.velocity_bounds(q)
        assert np.all(np.isfinite(res.qdot))
        assert np.all(res.qdot >= lb) and np.all(res.qdot <= ub)
        nxt = q + res.qdot * loop.dt
        assert np.all(nxt >= m.lower - 1e-12) and np.all(nxt <= m.upper + 1e-12)
        loop.q = np.clip(nxt, m.lower, m.upper)
        loop.k += 1
        if window:
            s.controller.set_last_command(res.qdot)
            if res.ok:  # the solver's own answer is inside the bounds (not made so by a clip)
                assert np.all(res.asked >= lb - 1e-6) and np.all(res.asked <= ub + 1e-6)
    assert s.controller.fallbacks <= ticks // 100
    if window:
        assert s.controller.stage2_skipped <= ticks // 100


def test_strict_priority_leaves_the_gaze_untouched_while_nodding():
    """With nodding as a strict secondary task, J·q̇ = ẋ to solver precision every tick, while the
    neck pitch follows A·sin(ωt); the soft form does trade some gaze for nodding."""
    residual = {}
    for priority in ("strict", "soft"):
        s = make_system(TASKS / "nodding.yaml", [*KINEMATIC, f"controller.qp.priority={priority}"],
                        "qp")
        loop = Loop(s)
        worst = 0.0
        pitch_err = []
        for _ in range(600):
            q, t = loop.q.copy(), loop.t
            r, rdot = s.scenario.target(t)
            loop.tick()
            s.model.update(q)
            gaze = s.tasks.gaze.rows(s.model, TickState(q, r, rdot, t))
            worst = max(worst, float(np.max(np.abs(gaze.A @ loop.log.qdot[-1] - gaze.b))))
            if t > 2.0:
                pitch_err.append(q[0] - s.tasks.nodding.reference(t))
        residual[priority] = worst
        if priority == "strict":
            assert worst <= 1e-6
            # the pitch tracks the sinusoid (lag of a first-order follower, Kn = 10/s)
            assert np.max(np.abs(pitch_err)) < 0.1
            amp = np.ptp(np.asarray(loop.log.q)[200:, 0]) / 2
            assert amp == pytest.approx(s.tasks.nodding.amplitude_rad, rel=0.1)
    assert residual["soft"] > 100 * residual["strict"]


RENDERED_NODDING = Path(__file__).resolve().parent / "data" / "strict_nodding_rendered_ticks.npz"


def test_strict_priority_keeps_its_command_continuous_on_rendered_nodding_ticks():
    """Ticks 690–714 of the rendered nodding run under strict priority (the states the controller
    saw, recorded by the code named in the file): there, imposing the near-null direction of the
    converged gaze rows (σ ≈ 1e-8) swung the neck roll by 0.16 rad/s and swapped eye tilt and head
    pitch for a tick (max narrow error 1.5 → 4.4 px). Replayed (each tick's rate window around the
    command the controller itself gave), no joint's command moves more than 0.05 rad/s a tick and
    the gaze rows still get ẋ."""
    with np.load(RENDERED_NODDING) as f:
        st = {k: f[k] for k in f.files}
    assert np.max(np.abs(np.diff(st["qdot"], axis=0))) > 0.4  # the recorded run's jump
    s = make_system(TASKS / "nodding.yaml", [*KINEMATIC, "controller.qp.priority=strict",
                                             "tasks.nodding.mode=secondary"], "qp")
    c = s.controller
    c.set_last_command(st["last"][0])
    sent, worst = [], 0.0
    for k in range(len(st["t"])):
        q, r, rdot, t = st["q"][k], st["r"][k], st["rdot"][k], float(st["t"][k])
        c.set_base_twist(st["twist"][k])
        res = c.step(q, r, rdot, t)
        assert res.ok, (k, res.status)
        c.set_last_command(res.qdot)
        sent.append(res.qdot)
        gaze = s.tasks.gaze.rows(c.model, TickState(q, r, rdot, t, c.base_twist))
        worst = max(worst, float(np.max(np.abs(gaze.A @ res.qdot - gaze.b))))
    assert np.max(np.abs(np.diff(sent, axis=0))) < 0.05
    assert worst < 1e-6


def _objective(ctrl, q, r, t, qdot):
    """The soft QP's objective Σ wᵢ‖Aᵢq̇ − bᵢ‖² + λ‖q̇‖²_W at qdot."""
    ctrl.model.update(q)
    state = TickState(q, r, np.zeros(3), t)
    rows = [ctrl.tasks.gaze.rows(ctrl.model, state), *ctrl.tasks.secondary_rows(ctrl.model, state)]
    f = sum(x.weight * float(np.sum((x.A @ qdot - x.b) ** 2)) for x in rows)
    return f + ctrl.damping * float(np.sum(ctrl.W * qdot**2))


def test_qp_and_placo_solve_the_same_problem():
    """placo (its own QP, exact active set) and ours on DAQP and on OSQP, same tasks and limits,
    random states with many bounds active. Where the optimum is well conditioned (no bound
    active) the q̇ agree to 1e-6 rad/s (DAQP) / 1e-4 (OSQP, first order); everywhere the
    objective values agree to 1e-5 relative — along directions only λ = 1e-6 pins down, q̇ itself
    is ill-conditioned and may differ without either being worse."""
    tasks = [*KINEMATIC, "tasks.nodding.mode=secondary", "tasks.joint_limits.enabled=true"]
    placo = make_system(TASKS / "joint_limits.yaml", tasks, "placo").controller
    exact = make_system(TASKS / "joint_limits.yaml",
                        [*tasks, "controller.qp.solver=daqp", "controller.qp.eps_abs=1e-9"],
                        "qp").controller
    # eps 1e-9 for an accurate comparison; OSQP, first order, needs more than its default 4000
    # iterations for that on one of these states (the braking bounds narrow the box near a limit)
    osqp = make_system(TASKS / "joint_limits.yaml", [*tasks, "controller.qp.eps_abs=1e-9",
                                                     "controller.qp.max_iter=10000"],
                       "qp").controller
    rng = np.random.default_rng(5)
    saturated = 0
    for _ in range(200):
        q, r = _random_state(placo.model, rng, margin=0.0)
        t = float(rng.uniform(0, 10))
        a = placo.step(q, r, np.zeros(3), t)
        b = exact.step(q, r, np.zeros(3), t)
        c = osqp.step(q, r, np.zeros(3), t)
        assert a.ok and b.ok and c.ok, (a.status, b.status, c.status)
        fa = _objective(exact, q, r, t, a.qdot)
        fb, fc = (_objective(exact, q, r, t, x.qdot) for x in (b, c))
        assert fb <= fa * (1 + 1e-5) + 1e-9 and fc <= fa * (1 + 1e-5) + 1e-9
        assert fc == pytest.approx(fb, rel=1e-5, abs=1e-9)  # our two backends agree
        if _unsaturated(placo, q, a.qdot):
            assert np.max(np.abs(a.qdot - b.qdot)) < 1e-6
            assert np.max(np.abs(a.qdot - c.qdot)) < 1e-4
        else:
            saturated += 1
    assert saturated > 20


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
def test_reachable_static_target_is_centred_from_any_start(mode):
    rng = np.random.default_rng(6)
    for _ in range(6):
        s = make_system(overrides=["run.duration_s=5"], mode=mode)
        m = s.model
        q0 = m.random_configuration(rng, margin=0.05)
        s.q0[:] = q0
        s.sim.reset(q0[: m.n_joints])
        m.update(m.rest)
        target = m.tips()[:3] + rng.uniform([0.2, -0.4, -0.3], [2.0, 0.4, 0.3])
        s.scenario.position_m = target
        log = Loop(s).run()
        uv = log.uv[-1]
        for c, cam in enumerate(log.cameras):
            if "narrow" in cam:
                err = np.hypot(uv[c, 0] - m.cameras[cam].cx, uv[c, 1] - m.cameras[cam].cy)
                assert err < 0.1, (mode, cam, q0, target, err)


def test_pan_tilt_head_tracks_too():
    s = make_system(TASKS / "pan_tilt.yaml", ["run.duration_s=3"], "qp")
    log = Loop(s).run()
    cam = s.model.cameras["camera"]
    assert np.hypot(log.uv[-1][0, 0] - cam.cx, log.uv[-1][0, 1] - cam.cy) < 0.1


@pytest.mark.parametrize("solver", ["osqp", "boxqp"])
def test_compiled_tick_refuses_wrong_shapes(solver):
    """The compiled tick indexes without bounds checks: wrong shapes never reach it."""
    s = make_system(overrides=[*KINEMATIC, f"controller.qp.solver={solver}"], mode="qp")
    c, q = s.controller, s.q0
    r, rdot = np.array([1.0, 0.0, 1.6]), np.zeros(3)
    for args in ((q[:-1], r, rdot), (q, r[:2], rdot), (q, r, np.zeros((3, 1)))):
        with pytest.raises(ValueError, match="shape"):
            c.step(*args, 0.0)
    assert c.step(q, r, rdot, 0.0).ok


def test_compiled_osqp_tick_after_reset_is_a_fresh_controller():
    """reset() builds a new OSQP solver; the compiled tick must then use it, not the old one."""
    s = make_system(overrides=[*KINEMATIC], mode="qp")
    c = s.controller
    fresh = make_system(overrides=[*KINEMATIC], mode="qp").controller
    r, rdot = np.array([1.2, 0.2, 1.5]), np.array([0.0, 0.1, 0.0])
    for _ in range(3):
        c.step(s.q0, r, rdot, 0.0)
        c.reset()
    assert c._osqp_c is not None
    for k in range(5):
        a, b = c.step(s.q0, r, rdot, 0.01 * k), fresh.step(s.q0, r, rdot, 0.01 * k)
        assert a.ok and np.array_equal(a.qdot, b.qdot)


@pytest.mark.parametrize("solver", ["osqp", "daqp", "proxsuite", "boxqp"])
def test_the_soft_qps_own_constraints_put_its_answer_at_a_bound(solver):
    """Where a bound binds, the soft QP's raw answer (before any clipping) is the solver's
    constrained optimum: inside the bounds, and as good as the exact box-QP solution — not the
    unconstrained optimum projected onto the bounds, which is worse (a QP solved with loose
    bounds and clipped afterwards fails here)."""
    from qp_gaze.kernels.box_qp import solve_box_qp

    s = make_system(TASKS / "joint_limits.yaml", [*KINEMATIC, f"controller.qp.solver={solver}"],
                    mode="qp")
    c, m = s.controller, s.model
    rng = np.random.default_rng(8)
    binding = failed = 0
    for _ in range(40):
        q = m.random_configuration(rng, margin=0.0)
        r = m.tips()[:3] + rng.uniform([0.3, -2.0, -2.0], [1.0, 2.0, 2.0])
        res = c.step(q, r, np.zeros(3), 0.0)
        if not res.ok:  # a solver failure sends the fallback (tests/test_solver_faults.py)
            failed += 1
            continue
        assert res.raw_qdot is not None
        k = c._tick
        H, g, lb, ub = k.H.copy(), k.g.copy(), k.lb.copy(), k.ub.copy()
        exact = np.empty(m.nq)
        assert solve_box_qp(H, g, lb, ub, exact, np.empty((m.nq + 2, m.nq)),
                            np.empty(m.nq, np.int64), 100) >= 0

        def f(x, H=H, g=g):
            return 0.5 * x @ H @ x + g @ x

        projected = np.clip(np.linalg.solve(H, -g), lb, ub)
        raw = res.raw_qdot
        assert np.all(raw >= lb - 1e-6) and np.all(raw <= ub + 1e-6)
        scale = abs(f(exact)) + 1e-12
        assert f(raw) - f(exact) <= 1e-6 * scale + 1e-9
        if f(projected) - f(exact) > 1e-3 * scale:  # a bound binds and couples the joints
            binding += 1
    assert binding >= 10 and failed <= 2
