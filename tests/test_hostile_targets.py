"""Hostile targets, one by one, for every controller: safe, finite, and a stated degradation."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.loop import Loop
from tests.conftest import KINEMATIC, make_system


def _targets(model):
    model.update(model.rest)
    left, right = model.camera_pose("left_narrow")[1], model.camera_pose("right_narrow")[1]
    mid = 0.5 * (left + right)
    return {
        "behind the head": mid + np.array([-1.0, 0.0, 0.0]),
        "inside the head (2 cm from an eye)": left + np.array([0.0, 0.0, 0.02]),
        "on the eyes' baseline, between them": mid,
        "on the baseline, beside the head": left + 0.5 * (left - right)
        / np.linalg.norm(left - right),
        "100 m away": mid + np.array([100.0, 30.0, 10.0]),
        "NaN": np.array([np.nan, 0.0, 1.6]),
        "inf": np.array([np.inf, 0.0, 1.6]),
    }


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
def test_hostile_targets_keep_the_head_safe(mode):
    s = make_system(overrides=list(KINEMATIC), mode=mode)
    m = s.model
    for name, target in _targets(m).items():
        s.scenario.kind = "static"
        s.scenario.position_m = target
        loop = Loop(s)
        loop.q = s.q0.copy()
        s.sim.reset(loop.q[: m.n_joints])
        for _ in range(150):
            loop.tick()
        q, qdot = np.asarray(loop.log.q), np.asarray(loop.log.qdot)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(qdot)), name
        assert np.all(q >= m.lower - 1e-12) and np.all(q <= m.upper + 1e-12), name
        assert np.all(np.abs(qdot) <= m.velocity_limit + 1e-12), name
        assert loop.stats.sent_beyond_limits == 0, name
        if name in ("NaN", "inf"):  # stated: hold the last finite estimate (here: rest point)
            assert loop.stats.nonfinite_estimates == 150, name
            # the head stays at rest; the eyes verge on the rest point 1 m ahead (0.044 rad)
            assert np.max(np.abs(q[:, : m.n_joints] - m.rest[: m.n_joints])) < 0.05, name
        else:  # stated: saturate at the bounds, the solver still solves (or falls back safely)
            assert all(st == "solved" or st.startswith("fallback") for st in loop.log.status)
        # the virtual lengths stay in their range however absurd the target
        n = m.n_joints
        assert np.all(q[:, n:] >= 0.05 - 1e-12) and np.all(q[:, n:] <= 10.0 + 1e-12)


def test_two_metre_jump_between_ticks():
    s = make_system(overrides=[*KINEMATIC, "scenario.kind=waypoints",
                               "scenario.points_m=[[1.0,0.0,1.6],[1.0,0.0,1.6],[1.0,2.0,1.6]]",
                               "scenario.times_s=[0.0,1.0,1.01]"], mode="qp")
    loop = Loop(s)
    for _ in range(400):
        loop.tick()
    qdot = np.asarray(loop.log.qdot)
    assert np.all(np.abs(qdot) <= s.model.velocity_limit + 1e-12)  # saturated, not wild
    uv = loop.log.uv[-1][loop.log.cameras.index("left_narrow")]
    assert np.hypot(uv[0] - 320, uv[1] - 240) < 1.0  # and it caught up
