"""Foveal perception (perception.foveal): the narrow pair triangulates once both narrow cameras
see the target, so a head with model errors centres it in the narrow images (the physics of the
wide-only floor: qp_gaze/perception/pipeline.py, README "Model errors")."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.experiment import run_experiment
from qp_gaze.loop import Loop
from qp_gaze.system import build
from tests.conftest import TASKS

# head 7 of the joint-zero study: eye-pan zeros −0.99° / +0.75° (Δ = 1.74°), the worst of
# seeds 0–19 wide-only — 10.9 px, vertically, at every distance
HEAD_7 = ["sim.kind=mujoco", "perception.mode=projected", "model_errors.joint_offset_deg=1",
          "model_errors.seed=7", "scenario.kind=steps",
          "scenario.points_m=[[0.395,0.0,1.62],[4.095,0.0,1.62]]", "scenario.dwell_s=1.5",
          "run.duration_s=3.0", "run.settle_s=1.0"]


def _worst_narrow_px(summary) -> float:
    return max(summary["pixel_error"][c]["max_px"] for c in ("left_narrow", "right_narrow"))


def test_foveal_perception_centres_what_the_wide_pair_cannot():
    wide = run_experiment(TASKS / "default.yaml", HEAD_7, mode="qp").summary
    fov = run_experiment(TASKS / "default.yaml", [*HEAD_7, "perception.foveal=true"],
                         mode="qp").summary
    assert _worst_narrow_px(wide) > 9.0  # the wide pair's parallax floor, f_n·(h/B)·|Δ|
    assert _worst_narrow_px(fov) < 0.5  # measured 0.03 px
    for s in (wide, fov):
        assert s["perception_ticks"] == {"seen": 300}


def test_the_wide_pair_finds_the_target_and_the_narrow_pair_takes_over():
    """Far off the narrow cameras' 22° the estimate is the wide pair's; once the head has
    turned onto the target both narrow cameras see it and the estimate is theirs."""
    cfg = load_config(TASKS / "default.yaml", [
        "sim.kind=mujoco", "perception.mode=projected", "perception.foveal=true",
        "scenario.position_m=[1.0,0.45,1.75]"])
    loop = Loop(build(cfg))
    loop.tick()
    first = loop.s.perception.last_observation
    assert not first.foveal and np.isnan(first.narrow_uv).any()  # 24° off: wide only
    while loop.t < 1.5:
        loop.tick()
    obs = loop.s.perception.last_observation
    assert obs.foveal and np.all(np.isfinite(obs.narrow_uv))
    np.testing.assert_allclose(obs.narrow_uv, [[320.0, 240.0]] * 2, atol=0.5)
    assert loop.s.perception.estimate(loop.t).foveal


def test_without_foveal_nothing_changes():
    """Off (the default, the paper's set-up), the narrow cameras are never looked at."""
    cfg = load_config(TASKS / "default.yaml", ["sim.kind=mujoco", "perception.mode=projected"])
    s = build(cfg)
    assert not s.perception.foveal and s.perception.narrow == ()
    loop = Loop(s)
    for _ in range(20):
        loop.tick()
    obs = s.perception.last_observation
    assert not obs.foveal and obs.narrow_uv.shape == (0, 2)


@pytest.mark.parametrize("bad", ["perception.foveal=3", "perception.foveal=maybe"])
def test_foveal_is_a_boolean(bad):
    from qp_gaze.errors import ConfigError

    with pytest.raises(ConfigError, match=r"perception\.foveal"):
        load_config(TASKS / "default.yaml", [bad])


def test_rendered_foveal_perception_segments_the_narrow_images():
    """The narrow images are rendered and segmented like the wide ones (nominal head: 0.11 px
    over the distance sweep, against 0.94 px from the wide pair alone)."""
    res = run_experiment(TASKS / "distance_sweep.yaml", [
        "perception.foveal=true", "scenario.points_m=[[1.095,0.05,1.65]]",
        "scenario.dwell_s=1.5", "run.duration_s=1.5", "run.settle_s=1.0"], mode="qp")
    obs = res.system.perception.last_observation
    assert obs.foveal and np.all(np.isfinite(obs.narrow_uv))
    assert _worst_narrow_px(res.summary) < 0.5


def test_beyond_its_max_depth_the_narrow_pair_hands_back_to_the_wide_one():
    """Head 47 of the combined-error study (links ±3 mm, zeros ±1°, mounts ±1°; the distance
    sweep as in `qp-gaze compare`): the narrow pair sees the target 4 m away at 20–40 m, and a
    loop through that depth wound up — the eyes 20° off, 239 px. Beyond foveal_max_depth_m the
    wide pair keeps the estimate: 38 px, the wide pair's own figure for this head."""
    res = run_experiment(TASKS / "distance_sweep.yaml", [
        "sim.kind=mujoco", "perception.mode=projected", "perception.foveal=true",
        "perception.pixel_noise_px=0.0", "scenario.dwell_s=1.5", "run.duration_s=7.5",
        "run.settle_s=1.0", "model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
        "model_errors.camera_mount_deg=1", "model_errors.seed=47"], mode="qp")
    obs = res.system.perception.last_observation
    assert not obs.foveal and np.all(np.isfinite(obs.narrow_uv))  # seen, not used
    assert _worst_narrow_px(res.summary) < 60.0
