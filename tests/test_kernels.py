"""The compiled kernels against the libraries they replace: pinocchio (kinematics), DAQP (QP)."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.kernels import box_qp
from qp_gaze.kernels.chain import Chain


def test_chain_kinematics_is_pinocchio(head_model):
    m = head_model
    chain = Chain.from_pinocchio(m.pin_model, {n: i for i, n in enumerate(m.names)},
                                 m.tip_frame_ids)
    x, J = np.empty(3 * len(m.eyes)), np.empty((3 * len(m.eyes), m.nq))
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = m.random_configuration(rng)
        m.update(q)
        chain.tips_jacobian(q, x, J)
        assert np.max(np.abs(x - m.tips())) <= 1e-12
        assert np.max(np.abs(J - m.tips_jacobian())) <= 1e-12


def test_eye_points_at_a_deferred_q_are_pinocchios(head_model):
    """The gaze state's per-tick read: at the compiled tick's deferred q, the compiled chain
    (pinocchio left deferred); else pinocchio's frames — the same points."""
    m = head_model
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = m.random_configuration(rng)
        m.defer_update(q)
        centres, tips = m.eye_points()
        assert m._deferred is not None  # no pinocchio update was needed
        m.update(q)
        ref_centres, ref_tips = m.eye_points()
        assert np.max(np.abs(centres - ref_centres)) <= 1e-12
        assert np.max(np.abs(tips - ref_tips)) <= 1e-12


def test_behaviour_kernels_are_the_python_rules():
    """The gaze errors and the events' speed and limit margin, compiled, give the numbers of
    the Python and numpy rules they replace (NaN where those give NaN)."""
    from qp_gaze.behaviour.events import _speed_and_margin
    from qp_gaze.behaviour.gaze_state import GazeState, angle_deg

    rng = np.random.default_rng(5)
    for _ in range(200):
        c, tips, r = rng.normal(size=(2, 3)), rng.normal(size=(2, 3)), rng.normal(size=3)
        d = tips - c
        g = GazeState(c, d / np.linalg.norm(d, axis=1)[:, None], tips)
        ref = [angle_deg(a, r - ci) for a, ci in zip(g.axes, c, strict=True)]
        assert g.errors_deg(r) == pytest.approx(ref, abs=1e-12)
        assert g.error_deg(r) == pytest.approx(max(ref), abs=1e-12)
        n = int(rng.integers(0, 5))
        q, qdot = rng.normal(size=n + 2), rng.normal(size=n + 2)
        lo, hi = q - rng.uniform(0, 1, n + 2), q + rng.uniform(0, 1, n + 2)
        if n and rng.random() < 0.3:
            (q, qdot, hi)[int(rng.integers(0, 3))][int(rng.integers(0, n))] = np.nan
        speed, nearest = _speed_and_margin(q, qdot, n, lo, hi)
        ref_speed = float(np.max(np.abs(qdot[:n]))) if n else 0.0
        ref_near = float(np.min(np.minimum(q[:n] - lo[:n], hi[:n] - q[:n]))) if n else np.inf
        np.testing.assert_array_equal([speed, nearest], [ref_speed, ref_near])


def test_chain_rejects_joints_it_cannot_compute():
    import pinocchio as pin

    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ValueError, match=r"ball.*Spherical.*revolute and prismatic"):
        Chain.from_pinocchio(model, {"ball": 0}, [])


def _random_problem(rng, n, fixed=0):
    A = rng.normal(size=(6, n))
    H = A.T @ A + np.diag(rng.uniform(1e-6, 1.0, n))
    g = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3])
    lb = -rng.uniform(0.0, 2.0, n)
    ub = rng.uniform(0.0, 2.0, n)
    for i in rng.choice(n, fixed, replace=False):
        lb[i] = ub[i] = rng.uniform(-1, 1)
    return H, g, lb, ub


def _daqp(H, g, lb, ub):
    import daqp

    n = len(g)
    x, _, flag, _ = daqp.solve(H, g, np.zeros((0, n)), ub.copy(), lb.copy(),
                               np.zeros(n, dtype=np.int32))
    assert flag == 1
    return np.asarray(x)


@pytest.mark.parametrize("fixed", [0, 2])
def test_box_qp_gives_daqps_solution(fixed):
    rng = np.random.default_rng(fixed)
    n = 9
    work, state, x = np.empty((n + 2, n)), np.empty(n, np.int64), np.empty(n)
    active = 0
    for _ in range(300):
        H, g, lb, ub = _random_problem(rng, n, fixed)
        it = box_qp.solve_box_qp(H, g, lb, ub, x, work, state, 100)
        assert it > 0
        ref = _daqp(H, g, lb, ub)
        scale = 1.0 + np.max(np.abs(ref))
        assert np.max(np.abs(x - ref)) <= 1e-8 * scale
        assert np.all(x >= lb) and np.all(x <= ub)
        active += np.count_nonzero((state == box_qp.AT_LOWER) | (state == box_qp.AT_UPPER))
    assert active > 300  # the bounds were active, often


def test_box_qp_reports_what_it_cannot_solve():
    n = 3
    work, state, x = np.empty((n + 2, n)), np.empty(n, np.int64), np.empty(n)
    lb, ub = -np.ones(n), np.ones(n)
    g = np.array([1.0, -1.0, 0.5])
    not_convex = np.diag([1.0, -1.0, 1.0])
    assert box_qp.solve_box_qp(not_convex, g, lb, ub, x, work, state, 50) == box_qp.NOT_CONVEX
    crossed = ub.copy()
    crossed[1] = -2.0
    assert box_qp.solve_box_qp(np.eye(n), g, lb, crossed, x, work, state, 50) == \
        box_qp.INFEASIBLE
    assert box_qp.solve_box_qp(np.eye(n), g, lb, ub, x, work, state, 0) == \
        box_qp.MAX_ITER_FAILED
    nan_bounds = lb.copy()
    nan_bounds[0] = np.nan
    assert box_qp.solve_box_qp(np.eye(n), g, nan_bounds, ub, x, work, state, 50) == \
        box_qp.INFEASIBLE


def test_safety_layer_clips_and_counts_like_the_numpy_rule():
    from qp_gaze.kernels.safety import count_beyond, safety_layer

    rng = np.random.default_rng(5)
    n, dt, tol = 9, 0.01, 1e-9
    lower, upper = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
    vmax = rng.uniform(0.5, 3.0, n)
    amax = rng.uniform(5.0, 500.0, n)
    amax[7:] = np.inf  # the virtual lengths: no braking bound
    lag = rng.uniform(0.0, 0.05, n)
    stop = rng.uniform(0.0, 0.01, n)
    stop[7:] = 0.0
    lb, ub, out = np.empty(n), np.empty(n), np.empty(n)
    asked_total = braked = windowed = 0
    prev = np.zeros(n)
    for k in range(500):
        q = rng.uniform(lower - 0.05, upper + 0.05)  # sometimes beyond a limit already
        qdot = rng.normal(0, 4.0, n)
        if k % 50 == 0:
            qdot[3] = np.nan
        finite, overshoot, limited = safety_layer(q, qdot, lower, upper, vmax, amax, lag, stop,
                                                  dt, 7, prev, lb, ub, out)
        tau = dt + lag
        with np.errstate(invalid="ignore"):
            m_hi, m_lo = upper - q - stop, q - lower - stop  # to the stop margins
            brake_hi = np.where(m_hi > 0, np.sqrt((amax * tau) ** 2 + 2 * amax *
                                                  np.maximum(m_hi, 0)) - amax * tau, 0.0)
            brake_lo = np.where(m_lo > 0, np.sqrt((amax * tau) ** 2 + 2 * amax *
                                                  np.maximum(m_lo, 0)) - amax * tau, 0.0)
        brake_hi[7:] = brake_lo[7:] = np.inf
        ref_ub = np.minimum(np.clip((upper - q) / dt, -vmax, vmax), brake_hi)
        ref_lb = np.minimum(np.maximum(np.clip((lower - q) / dt, -vmax, vmax), -brake_lo),
                            ref_ub)
        braked += int(np.count_nonzero(brake_hi < np.clip((upper - q) / dt, -vmax, vmax)))
        step = np.where(np.isfinite(amax), amax * dt, np.inf)
        lo_w = np.where(np.isfinite(amax), np.clip(prev - step, ref_lb, ref_ub), ref_lb)
        hi_w = np.where(np.isfinite(amax), np.clip(prev + step, ref_lb, ref_ub), ref_ub)
        windowed += int(np.count_nonzero((lo_w > ref_lb) | (hi_w < ref_ub)))
        ub_pos = ref_ub
        ref_lb, ref_ub = lo_w, hi_w
        cmd = np.zeros(n) if not np.all(np.isfinite(qdot)) else qdot
        beyond = np.maximum(lower - q, q - upper)
        excess = np.maximum(beyond, 0.0) + tol

        def count(v, q=q, excess=excess):
            c = q + v * dt
            return int(np.count_nonzero(np.maximum(lower - c, c - upper) > excess))

        assert finite == bool(np.all(np.isfinite(qdot)))
        np.testing.assert_allclose(lb, ref_lb, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ub, ref_ub, rtol=1e-12, atol=1e-12)
        assert np.all(lb <= ub)
        np.testing.assert_array_equal(out, np.clip(cmd, lb, ub))
        inside = np.clip(cmd, np.minimum(np.maximum(np.clip((lower - q) / dt, -vmax, vmax),
                                                    -brake_lo), ub_pos), ub_pos)
        assert limited == int(np.count_nonzero(out != inside))
        asked = count_beyond(q, cmd, lower, upper, dt, tol)
        assert asked == count(cmd) and count_beyond(q, out, lower, upper, dt, tol) == 0
        assert overshoot == beyond[:7].max()
        asked_total += asked
        prev = out.copy()
    assert asked_total > 100
    assert braked > 100  # the braking bound did bind
    assert windowed > 100  # and the rate window


def test_a_servo_braking_at_its_bound_stops_inside_the_limit():
    """v_brake(m): moving v for one tick of lag τ then braking at a covers v·τ + v²/(2a) = m."""
    from qp_gaze.kernels.safety import braking_speed

    for m, a, tau in [(0.3, 29.1, 0.06), (0.01, 989.0, 0.04), (1e-6, 50.0, 0.01)]:
        v = braking_speed(m, a, tau)
        assert v * tau + v * v / (2 * a) == pytest.approx(m, rel=1e-9)
    assert braking_speed(0.0, 10.0, 0.01) == 0.0 and braking_speed(-1.0, 10.0, 0.01) == 0.0
    assert braking_speed(0.1, np.inf, 0.01) == np.inf


def test_a_joint_brakes_to_stop_its_stop_margin_inside_the_limit():
    """With a stop margin s, the braking bound is v_brake(m − s): 0 toward the limit from s
    inside it on (a joint pushed there is not driven further), the speed limit far from it,
    and away from the limit always free."""
    from qp_gaze.kernels.safety import braking_speed, velocity_bounds

    lower, upper = np.array([-0.5]), np.array([0.5])
    vmax, amax, lag, dt = np.array([3.0]), np.array([10.0]), np.array([0.05]), 0.01
    lb, ub = np.empty(1), np.empty(1)
    for s in (0.0, 0.002):
        stop = np.array([s])
        for q0 in (0.5 - s, 0.5 - s / 2):
            velocity_bounds(np.array([q0]), lower, upper, vmax, amax, lag, stop, dt, lb, ub)
            assert ub[0] == 0.0 and lb[0] < -0.1
        velocity_bounds(np.array([0.4]), lower, upper, vmax, amax, lag, stop, dt, lb, ub)
        assert ub[0] == pytest.approx(braking_speed(0.1 - s, 10.0, dt + 0.05), rel=1e-12)
