"""Scripted targets: positions and velocities are consistent."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.scenarios import Scenario


def _make(**kw):
    base = dict(kind="static", position_m=[1, 0, 1.6], amplitude_m=[0, 0, 0], frequency_hz=0,
                points_m=[], times_s=[], dwell_s=1.0)
    base.update(kw)
    return Scenario(**base)


@pytest.mark.parametrize("scenario", [
    _make(kind="sinusoid", amplitude_m=[0, 0, 1.0], frequency_hz=0.1),
    _make(kind="waypoints", points_m=[[1, 0, 1.6], [1, 0.5, 1.6], [2, 0.5, 1.0]],
          times_s=[0.5, 2.0, 4.0]),
])
def test_velocity_is_the_derivative_of_position(scenario):
    h = 1e-6
    for t in np.linspace(0.01, 4.9, 50):
        if scenario.kind == "waypoints" and np.min(np.abs(t - scenario.times_s)) < 1e-3:
            continue
        r_p, _ = scenario.target(t + h)
        r_m, _ = scenario.target(t - h)
        _, v = scenario.target(t)
        assert np.allclose((r_p - r_m) / (2 * h), v, atol=1e-5)


def test_waypoints_hold_before_and_after():
    s = _make(kind="waypoints", points_m=[[1, 0, 1.6], [2, 0, 1.6]], times_s=[1.0, 2.0])
    assert np.allclose(s.target(0.0)[0], [1, 0, 1.6]) and np.allclose(s.target(0.0)[1], 0)
    assert np.allclose(s.target(1.5)[0], [1.5, 0, 1.6])
    assert np.allclose(s.target(9.0)[0], [2, 0, 1.6]) and np.allclose(s.target(9.0)[1], 0)


def test_steps_restart_settling_at_each_step():
    s = _make(kind="steps", points_m=[[0.4, 0, 1.6], [1, 0, 1.6], [4, 0, 1.6]], dwell_s=3.0)
    assert np.allclose(s.target(3.5)[0], [1, 0, 1.6])
    assert s.segment(3.5) == 1 and s.segment_start(3.5) == 3.0
    assert s.segment(100.0) == 2 and s.segment_start(100.0) == 6.0
