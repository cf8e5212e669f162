"""The loop's own guards: a NaN estimate is never handed to a controller; lost → rest."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qp_gaze.loop import Loop
from tests.conftest import KINEMATIC, TASKS, make_system

# a target below a tight head-pitch limit: every controller is driven into it
TIGHT_PITCH = ["limits.position_rad.head_pitch=[-0.05,0.05]", "scenario.position_m=[1.0,0.0,0.9]"]


def test_non_finite_estimate_holds_the_last_good_one():
    s = make_system(overrides=list(KINEMATIC), mode="qp")
    loop = Loop(s)
    real = s.perception.estimate
    seen = []

    def flaky(t):
        est = real(t)
        if 0.5 <= t < 0.6:
            est = dataclasses.replace(est, r=np.full(3, np.nan), rdot=np.full(3, np.inf))
        return est

    s.perception.estimate = flaky
    real_step = s.controller.step

    def spy(q, r, rdot, t):
        seen.append((np.asarray(r).copy(), np.asarray(rdot).copy()))
        return real_step(q, r, rdot, t)

    s.controller.step = spy
    for _ in range(100):
        loop.tick()
    assert loop.stats.nonfinite_estimates == 10
    assert all(np.all(np.isfinite(r)) and np.all(np.isfinite(v)) for r, v in seen)
    assert np.allclose(seen[55][0], seen[49][0])  # held the last good estimate
    assert np.all(np.isfinite(np.asarray(loop.log.qdot)))


def test_safety_layer_clips_a_controller_that_ignores_the_limits():
    s = make_system(overrides=[*KINEMATIC, *TIGHT_PITCH], mode="pinv")
    loop = Loop(s)
    for _ in range(300):
        loop.tick()
    assert loop.stats.limit_violations > 0  # pinv asked to go past the limit …
    assert loop.stats.sent_beyond_limits == 0  # … and was never let
    i = s.model.index("head_pitch")
    assert np.max(np.abs(np.asarray(loop.log.q)[:, i])) <= 0.05 + 1e-12


def test_a_joint_beyond_its_limit_is_pulled_back_and_that_is_no_violation():
    s = make_system(overrides=list(KINEMATIC), mode="qp")
    loop = Loop(s)
    i = s.model.index("neck_pitch")
    loop.q[i] = s.model.upper[i] + 0.05  # e.g. a servo overshoot
    lb, ub = s.controller.velocity_bounds(loop.q)
    assert loop._beyond_limits(np.clip(np.zeros(s.model.nq), lb, ub)) == 0
    away = np.zeros(s.model.nq)
    away[i] = 0.1  # further out
    assert loop._beyond_limits(away) == 1


def _reference_bounds(m, q, dt, prev):
    """The bounds the sim may receive, in numpy (independent of qp_gaze.kernels.safety):
    velocity, position one tick ahead, braking distance (to stop the stop margin inside), then the
    rate window around the previous command."""
    v, a, tau = m.velocity_limit, m.deceleration_limit, dt + m.servo_lag
    lo = np.clip((m.lower - q) / dt, -v, v)
    hi = np.clip((m.upper - q) / dt, -v, v)
    finite = np.isfinite(a)
    aa = np.where(finite, a, 1.0)

    def brake(margin):
        s = np.sqrt((aa * tau) ** 2 + 2 * aa * np.maximum(margin, 0.0)) - aa * tau
        return np.where(finite, np.where(margin > 0, s, 0.0), np.inf)

    hi = np.minimum(hi, brake(m.upper - q - m.stop_margin))  # to stop its margin inside
    lo = np.minimum(np.maximum(lo, -brake(q - m.lower - m.stop_margin)), hi)
    step = np.where(finite, aa * dt, np.inf)
    return (np.where(finite, np.clip(prev - step, lo, hi), lo),
            np.where(finite, np.clip(prev + step, lo, hi), hi))


def _spy_on_sim(loop):
    """Record (q before the step, the q̇ the sim was given) of every sim.step call."""
    sim, calls = loop.s.sim, []
    real = sim.step

    def step(qdot, dt):
        calls.append((loop.q.copy(), np.array(qdot, float)))
        return real(qdot, dt)

    sim.step = step
    return calls


def _check_calls(m, calls, dt):
    n = m.n_joints
    prev = np.zeros(m.nq)
    at_bound = 0
    for q, qdot in calls:
        lb, ub = _reference_bounds(m, q, dt, prev)
        assert np.all(np.isfinite(qdot))
        assert np.all(qdot >= lb[:n] - 1e-12) and np.all(qdot <= ub[:n] + 1e-12)
        nxt = q[:n] + qdot * dt
        assert np.all(nxt >= m.lower[:n] - 1e-12) and np.all(nxt <= m.upper[:n] + 1e-12)
        at_bound += int(np.any(np.isclose(qdot, lb[:n], atol=1e-12, rtol=0)
                               | np.isclose(qdot, ub[:n], atol=1e-12, rtol=0)))
        prev = np.zeros(m.nq)
        prev[:n] = qdot
    return at_bound


def test_what_the_kinematic_sim_receives_is_inside_the_bounds():
    """Spy on sim.step: a controller that ignores the limits (pinv, target below a tight
    head-pitch limit) asks past them, and what reaches the sim is inside the velocity, position,
    braking and rate bounds all the same — the loop's counters are not the check."""
    s = make_system(overrides=[*KINEMATIC, *TIGHT_PITCH], mode="pinv")
    loop = Loop(s)
    calls = _spy_on_sim(loop)
    for _ in range(200):
        loop.tick()
    assert loop.stats.limit_violations > 0  # pinv asked past a limit
    assert _check_calls(s.model, calls, loop.dt) > 20  # and the bounds did bind


def test_what_mujoco_receives_is_inside_the_bounds_and_the_joints_stop_at_their_limits():
    """The same spy on the MuJoCo closed loop, down to MuJoCo's own arrays: the servos' ctrl is
    the command the loop sent, their set-points (act) stay inside the limits, and the measured
    joints do not overshoot a limit by more than 1 mrad although pinv drives the head pitch into
    its limit at full speed."""
    s = make_system(overrides=["sim.kind=mujoco", "perception.mode=truth",
                               *TIGHT_PITCH], mode="pinv")
    loop = Loop(s)
    calls = _spy_on_sim(loop)
    sim, m, n = s.sim, s.model, s.model.n_joints
    for _ in range(150):
        loop.tick()
        np.testing.assert_array_equal(sim.data.ctrl[sim._ps], calls[-1][1])
        sp = sim.data.act[sim._as] - sim.joint_offset
        assert np.all(sp >= m.lower[:n] - 1e-12) and np.all(sp <= m.upper[:n] + 1e-12)
    assert _check_calls(m, calls, loop.dt) > 10
    assert loop.stats.limit_violations > 0
    assert loop.stats.max_overshoot <= 1e-3
    sim.close()


def test_asked_past_a_limit_is_counted_on_the_solvers_raw_answer():
    """The loop counts what the controller's solver asked, before the controller clipped it:
    a result whose command was clipped into the bounds but whose raw answer goes past a limit
    is a violation."""
    s = make_system(overrides=list(KINEMATIC), mode="qp")
    loop = Loop(s)
    i = s.model.index("head_pitch")
    real = s.controller.step

    def step(q, r, rdot, t):
        res = real(q, r, rdot, t)
        raw = res.asked.copy()
        raw[i] = (s.model.upper[i] - q[i]) / loop.dt + 1.0  # 1 rad/s past the limit
        return dataclasses.replace(res, raw_qdot=raw)

    s.controller.step = step
    for _ in range(10):
        loop.tick()
    assert loop.stats.limit_violations == 10
    assert loop.stats.sent_beyond_limits == 0


def test_the_qp_asks_nothing_past_a_limit_where_its_bounds_bind():
    """qp where pinv asks past the head-pitch limit: its bounds bind (commands at a bound) and
    its solver's raw answers never ask past a limit (a QP solved with loose bounds and clipped
    into them would)."""
    s = make_system(overrides=[*KINEMATIC, *TIGHT_PITCH], mode="qp")
    loop = Loop(s)
    calls = _spy_on_sim(loop)
    for _ in range(200):
        loop.tick()
    assert _check_calls(s.model, calls, loop.dt) > 10
    assert loop.stats.limit_violations == 0


def test_the_log_holds_what_was_sent_under_a_nodding_disturbance():
    """Nodding as a disturbance overrides the nodding joint's command: the log's q̇ is the one
    the sim got, so (kinematic sim, inside the limits) dq/dt of the log equals its q̇."""
    s = make_system(TASKS / "nodding.yaml", [*KINEMATIC, "tasks.nodding.mode=disturbance"],
                    mode="qp")
    loop = Loop(s)
    calls = _spy_on_sim(loop)
    for _ in range(150):
        loop.tick()
    n = s.model.n_joints
    q, qdot = np.asarray(loop.log.q)[:, :n], np.asarray(loop.log.qdot)[:, :n]
    np.testing.assert_allclose(np.diff(q, axis=0) / loop.dt, qdot[:-1], atol=1e-9)
    np.testing.assert_array_equal(np.array([c[1] for c in calls]), qdot)
    i = s.model.index("neck_pitch")
    assert np.max(np.abs(qdot[:, i])) > 0.5  # the disturbance did move the joint


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
def test_a_joint_driven_into_its_limit_stops_its_stop_margin_inside(mode):
    """limits.stop_margin_rad (2 mrad by default), or the robot file's servo deflection where
    larger (head pitch: 2.26 mrad): the kinematic head pitch, driven at a target below its
    tight limit, comes to rest that far inside it, not on it — whatever the controller (qp
    and placo by their own bounds, pinv by the safety layer)."""
    s = make_system(overrides=[*KINEMATIC, *TIGHT_PITCH], mode=mode)
    i = s.model.index("head_pitch")
    margin = s.model.stop_margin[i]
    deflection = s.cfg.robot.servo_deflection_rad["head_pitch"]
    assert deflection > 0.002 and margin == deflection
    loop = Loop(s)
    qs = []
    for _ in range(300):
        loop.tick()
        qs.append(loop.q[i])
    qs = np.asarray(qs)
    to_limit = np.minimum(qs - s.model.lower[i], s.model.upper[i] - qs)
    assert to_limit.min() >= margin - 1e-9
    assert to_limit[-1] < margin + 5e-4  # it did go there
