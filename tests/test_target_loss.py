"""Target loss: hold, predict, return to rest, re-acquire (occluder and leaving the view)."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.loop import Loop
from qp_gaze.metrics import reacquisitions
from qp_gaze.system import build
from tests.conftest import TASKS


@pytest.fixture(scope="module")
def run():
    cfg = load_config(TASKS / "target_loss.yaml", ["perception.mode=projected"])
    s = build(cfg)
    loop = Loop(s)
    rest_dist = []
    while loop.t < cfg.run.duration_s - 1e-9:
        loop.tick()
        n = s.model.n_joints
        rest_dist.append(float(np.max(np.abs(loop.q[:n] - s.model.rest[:n]))))
    return cfg, s, loop.log, np.asarray(rest_dist)


def _first(log, status, after):
    t = np.asarray(log.t)
    k = next(i for i, (ti, st) in enumerate(zip(t, log.perception, strict=True))
             if ti >= after and st == status)
    return t[k]


def test_occluded_target_is_held_then_predicted_then_lost(run):
    cfg, _, log, _ = run
    p = cfg.perception
    start, end = cfg.scenario.occlusion_s
    frame = 1.0 / p.rate_hz
    t_held = _first(log, "held", 1.0)
    assert start <= t_held <= start + frame + 0.011
    assert _first(log, "predicted", t_held) == pytest.approx(t_held + p.hold_s, abs=0.011)
    assert _first(log, "lost", t_held) == pytest.approx(t_held + p.hold_s + p.predict_s,
                                                        abs=0.011)
    assert _first(log, "seen", t_held) == pytest.approx(end, abs=frame + 0.011)


def test_lost_target_sends_the_head_to_rest(run):
    cfg, _, log, rest_dist = run
    t = np.asarray(log.t)
    lost = np.array([st == "lost" for st in log.perception])
    statuses = [log.status[k] for k in np.flatnonzero(lost)]
    assert all(st.startswith("lost") for st in statuses)
    first_lost_window = lost & (t < cfg.scenario.occlusion_s[1])
    k_end = np.flatnonzero(first_lost_window)[-1]
    assert rest_dist[k_end] < 0.5 * rest_dist[np.flatnonzero(first_lost_window)[0]]


def test_target_is_reacquired_after_occlusion_and_after_leaving_the_view(run):
    _, s, log, _ = run
    events = reacquisitions(log, s.model)
    assert len(events) == 2
    for e in events:
        assert e["unseen_for_s"] > 1.0
        assert e["centred_after_s"] is not None and e["centred_after_s"] < 1.5
    # and the end of the run is centred again
    uv = np.asarray(log.uv)[-1]
    for c, cam in enumerate(log.cameras):
        if "narrow" in cam:
            assert np.hypot(uv[c, 0] - 320, uv[c, 1] - 240) < 0.5


def test_rendered_perception_does_not_see_through_the_occluder():
    cfg = load_config(TASKS / "target_loss.yaml", ["run.duration_s=4.2"])
    s = build(cfg)
    loop = Loop(s)
    while loop.t < 4.2 - 1e-9:
        loop.tick()
    seen = [st for t, st in zip(loop.log.t, loop.log.perception, strict=True)
            if 3.05 < t < 4.2]
    assert seen and "seen" not in seen
