"""The loop's own guards: a NaN estimate is never handed to a controller; lost → rest."""

from __future__ import annotations

import dataclasses

import numpy as np

from qp_gaze.loop import Loop
from tests.conftest import KINEMATIC, make_system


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
    s = make_system(overrides=[*KINEMATIC, "limits.position_rad.head_pitch=[-0.05,0.05]",
                               "scenario.position_m=[1.0,0.0,0.9]"], mode="pinv")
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
