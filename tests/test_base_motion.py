"""A head on a moving body: the driven base, its IMU, and the VOR in the closed loop (issue 16).

The loop tests run tasks/base_yaw.yaml (the base yaws ±10° at 1 Hz, a static target 1.5 m
ahead) for 1.5 s of MuJoCo with the true target, and compare the narrow camera's error with the
VOR on and off (the visual loop alone).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.experiment import run_experiment
from qp_gaze.loop import Loop
from qp_gaze.perception.imu import Imu
from qp_gaze.sim.base_motion import AXES, BaseMotion, Sinusoid
from qp_gaze.system import build
from tests.conftest import TASKS

YAW = TASKS / "base_yaw.yaml"
SHORT = ["run.duration_s=1.5", "run.settle_s=0.5", "perception.mode=truth"]


def _narrow(summary: dict) -> dict:
    return summary["pixel_error"]["left_narrow"]


def _run(path=YAW, extra=()):
    return run_experiment(path, [*SHORT, *extra]).summary


# ------------------------------------------------------------------ the motion and the sim


def test_base_motion_derivatives_and_walking_preset():
    m = BaseMotion([Sinusoid("yaw", 0.2, 1.0, 0.3), Sinusoid("z", 0.02, 2.0, 0.0),
                    Sinusoid("yaw", 0.05, 3.0, 0.0)])
    t, h = 0.37, 1e-6
    q, qd, qdd = m.state(t)
    assert np.allclose(qd, (m.state(t + h)[0] - m.state(t - h)[0]) / (2 * h), atol=1e-6)
    assert np.allclose(qdd, (m.state(t + h)[1] - m.state(t - h)[1]) / (2 * h), atol=1e-4)
    assert q[AXES.index("yaw")] == pytest.approx(0.2 * math.sin(2 * math.pi * t + 0.3)
                                                 + 0.05 * math.sin(6 * math.pi * t))
    walk = BaseMotion.from_config(load_config(TASKS / "walking.yaml").base_motion)
    f = {s.axis: s.frequency_hz for s in walk.terms}
    assert f["z"] == pytest.approx(1.8) and f["y"] == f["yaw"] == f["roll"] == pytest.approx(0.9)
    assert BaseMotion.from_config(load_config(TASKS / "default.yaml").base_motion) is None
    with pytest.raises(ValueError, match="heave"):
        BaseMotion([Sinusoid("heave", 0.1, 1.0, 0.0)])


def test_the_driven_base_follows_its_motion_and_the_imu_reads_it():
    system = build(load_config(YAW))
    sim, motion = system.sim, system.sim.base_motion
    n = system.model.n_joints
    for _ in range(37):
        sim.step(np.zeros(n), 0.01)
    q, qd, _ = motion.state(sim.data.time)
    yaw = q[AXES.index("yaw")]
    R, p = sim.base_pose()
    assert np.allclose(R, [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                           [0, 0, 1]], atol=1e-9)
    assert np.allclose(p, 0.0, atol=1e-9)
    raw = sim.imu_raw()
    assert np.allclose(raw["gyro"], [0, 0, qd[AXES.index("yaw")]], atol=1e-9)
    assert np.allclose(raw["vel"], 0.0, atol=1e-9)
    assert raw["accel"][2] == pytest.approx(9.81, abs=1e-3)  # gravity, as a real IMU reads it
    # the head's servos hold it still relative to the base (its reaction does not move it)
    assert np.max(np.abs(sim.q)) < 1e-3
    sim.close()


@pytest.mark.parametrize("compensate", [True, False])
def test_the_servos_cancel_the_base_acceleration_as_they_cancel_gravity(compensate):
    """A lateral sway of 3 cm at 1.8 Hz under a head commanded to stand still: with the
    compensation (M·a on the head's joints) the neck roll does not sag; without it, it does."""
    cfg = load_config(YAW, ["base_motion.axes={y: {amplitude: 0.03, frequency_hz: 1.8, "
                            "phase_rad: 0.0}}",
                            f"base_motion.compensate_acceleration={str(compensate).lower()}"])
    system = build(cfg)
    sim, n = system.sim, system.model.n_joints
    worst = max(float(np.max(np.abs(sim.step(np.zeros(n), 0.01)))) for _ in range(60))
    sim.close()
    assert (worst < 1e-5) if compensate else (worst > 1e-3)


def test_a_fixed_base_leaves_the_scene_welded():
    system = build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco"]))
    sim = system.sim
    assert not sim.base_moving
    assert "base_yaw" not in [sim.model.joint(i).name for i in range(sim.model.njnt)]
    R, p = sim.base_pose()
    assert np.array_equal(R, np.eye(3)) and np.array_equal(p, np.zeros(3))
    with pytest.raises(ValueError, match="fixed base has no IMU"):
        sim.imu_raw()
    assert Loop(system).imu is None
    sim.close()


# ------------------------------------------------------------------ the IMU's signal model


def _raw(w: float) -> dict:
    return {"gyro": np.array([0.0, 0.0, w]), "accel": np.zeros(3),
            "quat": np.array([1.0, 0, 0, 0]), "vel": np.zeros(3)}


def test_imu_latency_interpolates_between_ticks_and_bias_adds():
    imu = Imu(0.0, (0.0, 0.0, 0.01), 0.0, 0.0, latency_s=0.015)
    for k in range(10):  # ω = 2·t, read every 10 ms: delayed by 15 ms = 1.5 ticks
        imu.push(0.01 * k, _raw(2.0 * 0.01 * k))
    r = imu.read(0.09)
    assert r.gyro[2] == pytest.approx(2.0 * (0.09 - 0.015) + 0.01, abs=1e-12)
    assert np.array_equal(r.twist[:3], np.zeros(3)) and r.twist[5] == r.gyro[2]
    early = Imu(0.0, (0, 0, 0), 0.0, 0.0, latency_s=0.05)
    early.push(0.0, _raw(1.0))
    early.push(0.01, _raw(3.0))
    assert early.read(0.01).gyro[2] == 1.0  # older than the first reading: the first one
    with pytest.raises(ValueError, match="time order"):
        early.push(0.01, _raw(0.0))


def test_imu_noise_has_its_sigma():
    imu = Imu(0.02, (0, 0, 0), 0.0, 0.0, latency_s=0.0, seed=3)
    w = []
    for k in range(2000):
        imu.push(0.01 * k, _raw(0.0))
        w.append(imu.read(0.01 * k).gyro)
    assert np.std(np.asarray(w)) == pytest.approx(0.02, rel=0.1)


# ------------------------------------------------------------------ the VOR in the loop


def test_vor_cancels_a_base_yaw_the_visual_loop_alone_does_not():
    on, off = _run(), _run(extra=["tasks.vor.enabled=false"])
    assert _narrow(on)["max_px"] < 2.0  # 5.5 px without the half-tick lead
    assert _narrow(off)["max_px"] > 20 * _narrow(on)["max_px"]
    assert _narrow(off)["slip_rms_px_s"] > 10 * _narrow(on)["slip_rms_px_s"]
    assert on["gaze_error_m"]["max"] < 0.01 < off["gaze_error_m"]["max"]
    # gain 0 is the visual loop alone
    zero = _run(extra=["tasks.vor.gain=0.0"])
    assert _narrow(zero)["max_px"] == pytest.approx(_narrow(off)["max_px"], rel=1e-9)


@pytest.mark.parametrize("extra", [["controller.qp.priority=strict"], ["controller.mode=pinv"]],
                         ids=["strict", "pinv"])
def test_vor_acts_on_the_numpy_path_too(extra):
    on, off = _run(extra=extra), _run(extra=[*extra, "tasks.vor.enabled=false"])
    assert _narrow(off)["max_px"] > 10 * _narrow(on)["max_px"]


def test_walking_preset_with_vor_stays_within_three_pixels_seen_by_the_wide_cameras():
    """Rendered perception on the moving base: the wide cameras' poses in the world depend on
    the base pose (the triangulation and the filter in the world, the controller in the base
    frame). The visual loop alone is as bad whatever perception (47 px in 4 s)."""
    on = _run(TASKS / "walking.yaml", ["perception.mode=rendered"])
    assert set(on["perception_ticks"]) == {"seen"}
    off = _run(TASKS / "walking.yaml", ["tasks.vor.enabled=false"])
    assert _narrow(on)["max_px"] <= 3.0
    assert _narrow(on)["slip_rms_px_s"] <= 12.0  # 8.05 px/s over 4 s (README)
    assert _narrow(off)["max_px"] > 10 * _narrow(on)["max_px"]


def test_imu_latency_degrades_the_vor_and_its_compensation_wins_most_back():
    err = [_narrow(_run(extra=[f"imu.latency_s={tau}"]))["max_px"] for tau in (0.0, 0.02)]
    assert err[1] > 1.5 * err[0]
    comp = _narrow(_run(extra=["imu.latency_s=0.02", "imu.compensate_latency=true"]))["max_px"]
    assert comp < 0.3 * err[1]  # 21 → 3.5 px (4 s, README)


def test_the_vor_uses_the_imu_gyro_bias_and_all():
    """A gyro bias is an apparent rotation: the VOR counter-rotates the eyes against it."""
    biased = _run(extra=["imu.gyro_bias_rad_s=[0.0,0.0,0.2]"])
    assert _narrow(biased)["max_px"] > 2 * _narrow(_run())["max_px"]


def test_a_fixed_base_is_unchanged_by_the_vor():
    """On a fixed base the twist is zero: the VOR on or off gives the same run, bit for bit."""
    base = ["sim.kind=mujoco", "scenario.kind=sinusoid", "scenario.amplitude_m=[0.0,0.1,0.05]",
            "scenario.frequency_hz=0.5", *SHORT]
    a = run_experiment(TASKS / "default.yaml", base)
    b = run_experiment(TASKS / "default.yaml", [*base, "tasks.vor.enabled=true"])
    assert np.array_equal(np.asarray(a.log.q), np.asarray(b.log.q))


# ------------------------------------------------------------------ stabilisation without vision

WALK = TASKS / "walking.yaml"
NARROW_F_PX = 1646.2572851104992  # the foveated head's narrow focal length


def _gaze_deg(res, t0: float) -> np.ndarray:
    """Per tick from t0: the larger angle of the two narrow cameras' optical axes off the target
    [deg] (from its true pixel)."""
    a = res.log.arrays()
    idx = [res.log.cameras.index(c) for c in ("left_narrow", "right_narrow")]
    e = np.linalg.norm(a["uv"][:, idx] - [320.0, 240.0], axis=2)
    return np.degrees(np.arctan(e.max(axis=1) / NARROW_F_PX))[a["t"] >= t0]


def _stabilise(extra=()):
    return run_experiment(WALK, ["perception.mode=truth", "run.duration_s=2.0",
                                 "run.settle_s=0.5", "scenario.commands=[{t_s: 0.5, "
                                 "stabilise: true}]", *extra])


def test_the_stabiliser_carries_a_world_point_and_never_a_nan():
    from qp_gaze.perception.stabiliser import Stabiliser

    st = Stabiliser(hold_on_loss=True)
    r = np.array([1.5, 0.0, 0.3])
    tw = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5])  # yaw at 0.5 rad/s
    assert st.reference("seen", r, np.zeros(3), tw, 0.01)[2] == "seen"
    for _ in range(100):  # 1 s: the point turns by −0.5 rad about z in the base frame
        p, v, status = st.reference("lost", r, np.zeros(3), tw, 0.01)
    assert status == "stabilised" and np.array_equal(v, np.zeros(3))
    assert np.allclose(p, [1.5 * math.cos(0.5), -1.5 * math.sin(0.5), 0.3], atol=1e-12)
    held, _, _ = st.reference("stabilise", r, np.zeros(3), np.full(6, np.nan), 0.01)
    assert np.array_equal(held, p)  # a NaN reading leaves it where it was
    fixed = Stabiliser(hold_on_loss=False)  # a fixed base: lost is lost (back to rest)
    fixed.reference("seen", r, np.zeros(3), tw, 0.01)
    assert fixed.reference("lost", r, np.zeros(3), tw, 0.01)[2] == "lost"


def test_stabilise_holds_the_fixated_point_from_the_imu_alone():
    """After ``stabilise`` the loop ignores perception (the target may move away: the gaze stays
    on the world point fixated then), integrating the IMU's twist; a gyro bias b turns the held
    point at |b| rad/s, as it would on a robot."""
    res = _stabilise()
    assert {"t": 0.5, "event": "command", "stabilise": True} in res.events
    assert _gaze_deg(res, 0.5).max() < 0.1  # 10 s of it: 0.038° (README)
    # perception is not listened to: a target that moves off after 0.6 s leaves the head
    # exactly where it would have been
    moved = _stabilise(["scenario.kind=waypoints", "scenario.times_s=[0.0,0.6,1.2]",
                        "scenario.points_m=[[1.5,0.0,1.62],[1.5,0.0,1.62],[1.5,0.4,1.8]]"])
    assert np.array_equal(np.asarray(moved.log.q), np.asarray(res.log.q))
    assert not np.array_equal(np.asarray(moved.log.r), np.asarray(res.log.r))
    # the bias: 0.01 rad/s about z over 1.5 s is 0.86°
    drift = _gaze_deg(_stabilise(["imu.gyro_bias_rad_s=[0.0,0.0,0.01]"]), 0.5)[-1]
    assert 0.6 < drift < 1.1


def test_a_lost_target_on_a_moving_base_is_held_not_abandoned():
    """Occluded longer than perception holds and predicts: on a moving base the stabiliser
    keeps the gaze on the last fixated point instead of returning to rest."""
    res = run_experiment(WALK, ["perception.mode=projected", "run.duration_s=2.0",
                                "run.settle_s=0.5", "scenario.occlusion_s=[0.5,5.0]"])
    a = res.log.arrays()
    lost = np.array(res.log.perception) == "lost"
    assert lost[a["t"] >= 1.3].all()  # 0.5 s + hold 0.2 s + predict 0.5 s
    assert set(np.array(res.log.status)[lost]) == {"solved"}  # not "lost: returning to rest"
    assert _gaze_deg(res, 1.3).max() < 0.2
