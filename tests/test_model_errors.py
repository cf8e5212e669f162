"""Model errors perturb the simulated head, not the controller's model."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.errors import ConfigError
from qp_gaze.system import build
from tests.conftest import TASKS

ERRS = ["sim.kind=mujoco", "model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
        "model_errors.camera_mount_deg=1", "model_errors.seed=7"]


def _camera_gap(system) -> tuple[float, float]:
    """Largest position [m] and rotation [rad] gap between the sim's and the model's cameras."""
    m = system.model
    m.update(system.q0)
    dp = da = 0.0
    for cam in m.cameras:
        R_m, p_m = m.camera_pose(cam)
        R_s, p_s = system.sim.camera_pose(cam)
        dp = max(dp, float(np.linalg.norm(p_s - p_m)))
        c = np.clip((np.trace(R_m.T @ R_s) - 1) / 2, -1, 1)
        da = max(da, float(np.arccos(c)))
    return dp, da


def test_no_errors_means_the_sim_matches_the_model():
    s = build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco"]))
    dp, da = _camera_gap(s)
    assert dp < 1e-9 and da < 1e-9
    assert np.all(s.sim.joint_offset == 0)


def _worst_case(system, link_m: float, joint_rad: float, mount_rad: float) -> tuple[float, float]:
    """The largest camera position [m] and rotation [rad] errors the perturbation sizes allow,
    to first order, from the nominal MuJoCo head at q0 — the largest over the cameras of:

    position ≤ Σ_bodies √3·link (each body on the camera's chain shifted by ≤ link per axis of
               its parent, carrying everything after it) + Σ_hinges joint·‖p_cam − anchor‖
               (a zero error turns the rest of the chain about the joint's axis); a mount
               rotation does not move the camera;
    rotation ≤ Σ_hinges joint + √3·mount (the mount's three rotations of ≤ mount about x, y, z);
               body shifts do not rotate anything.

    Products of the errors (≈ 1e-4 of the terms) are covered by a 2 % margin."""
    import mujoco

    sim = system.sim
    sim.reset(system.q0[: system.model.n_joints])
    M, D = sim.model, sim.data
    mujoco.mj_forward(M, D)
    dp = da = 0.0
    for cam in system.model.cameras:
        c = mujoco.mj_name2id(M, mujoco.mjtObj.mjOBJ_CAMERA, cam)
        bodies, b = [], int(M.cam_bodyid[c])
        while b > 0:
            bodies.append(b)
            b = int(M.body_parentid[b])
        joints = [j for b in bodies for j in range(M.body_jntadr[b],
                                                   M.body_jntadr[b] + M.body_jntnum[b])]
        assert all(M.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE for j in joints)
        arms = sum(float(np.linalg.norm(D.cam_xpos[c] - D.xanchor[j])) for j in joints)
        dp = max(dp, len(bodies) * np.sqrt(3) * link_m + joint_rad * arms)
        da = max(da, len(joints) * joint_rad + np.sqrt(3) * mount_rad)
    return 1.02 * dp, 1.02 * da


SIZES = {"link_offset_mm": 3e-3, "joint_offset_deg": np.deg2rad(1), "camera_mount_deg":
         np.deg2rad(1)}  # what ERRS sets, in m and rad


@pytest.mark.parametrize("only", [None, *SIZES], ids=["all", *SIZES])
def test_errors_move_the_cameras_within_what_their_sizes_allow(only):
    """±3 mm per body, ±1° per joint zero and per mount axis (ERRS): the cameras' errors are
    within the first-order worst case of those sizes (8 bodies and 6 hinges from the world to
    each camera: ≤ 61 mm and ≤ 7.9°, the old test allowed 80 mm and 15°; measured 11 mm and 2.1°
    for seed 7), each error kind
    moves only what it can (a mount turns, a body shift translates), and none is nil."""
    errs = [e for e in ERRS if only is None or not e.startswith("model_errors.") or only in e
            or "seed" in e]
    s = build(load_config(TASKS / "default.yaml", errs))
    dp, da = _camera_gap(s)
    size = {k: (v if only in (None, k) else 0.0) for k, v in SIZES.items()}
    bound_p, bound_a = _worst_case(build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco"])),
                                   size["link_offset_mm"], size["joint_offset_deg"],
                                   size["camera_mount_deg"])
    assert dp <= bound_p and da <= bound_a, (dp, bound_p, np.rad2deg([da, bound_a]))
    if only == "camera_mount_deg":
        assert dp < 1e-9 and da > np.deg2rad(0.2)
    elif only == "link_offset_mm":
        assert da < 1e-9 and dp > 1e-3
    else:
        assert dp > 1e-3 and da > np.deg2rad(0.2)
    if only is None:
        assert bound_p < 0.062 and bound_a < np.deg2rad(7.9)  # the figures in the docstring


def test_errors_leave_the_controllers_model_alone():
    s = build(load_config(TASKS / "default.yaml", ERRS))
    assert np.all(np.abs(s.sim.joint_offset) <= np.deg2rad(1) + 1e-12)
    assert np.any(s.sim.joint_offset != 0)
    # the controller's model is untouched: the same as without errors
    nominal = build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco"]))
    nominal.model.update(nominal.q0)
    s.model.update(s.q0)
    assert np.allclose(nominal.model.tips(), s.model.tips(), atol=0)


def test_joint_offset_is_what_the_encoder_gets_wrong():
    s = build(load_config(TASKS / "default.yaml", ERRS))
    q = s.q0[: s.model.n_joints] + 0.1
    s.sim.reset(q)
    true = s.sim.data.qpos[s.sim._qadr]
    assert np.allclose(s.sim.q, q, atol=1e-12)
    assert np.allclose(true - s.sim.q, s.sim.joint_offset, atol=1e-12)


def test_same_seed_same_head_other_seed_other_head():
    a = build(load_config(TASKS / "default.yaml", ERRS)).sim
    b = build(load_config(TASKS / "default.yaml", ERRS)).sim
    c = build(load_config(TASKS / "default.yaml", [*ERRS, "model_errors.seed=8"])).sim
    assert np.array_equal(a.model.body_pos, b.model.body_pos)
    assert not np.array_equal(a.model.body_pos, c.model.body_pos)


def test_model_errors_need_the_mujoco_sim():
    with pytest.raises(ConfigError, match=r"need sim\.kind: mujoco"):
        build(load_config(TASKS / "default.yaml", ["model_errors.link_offset_mm=1"]))


# Eye-pan zero errors of two heads of the distance sweep's model-error experiment (joint zeros
# ±1°): seed 10 over-estimates the depth of a target 4 m ahead 5–9× (vergence error −1.11°
# against 1.26° of vergence), seed 16 sees its rays diverge (+1.71°, the left pan's −0.96° the
# other way). Before the far-target work: 230 px (the virtual links saturated at 10 m) and the
# target "lost" (31 px, the head at rest).
PAN_OFFSETS_DEG = {10: (-0.73, +0.38), 16: (-0.96, +0.75)}
FAR_AT_RANGE_PX = {10: 10.0, 16: 10.0}  # the goal; measured 7.0 px and 9.6 px


@pytest.mark.parametrize("seed", sorted(PAN_OFFSETS_DEG))
def test_uncalibrated_eye_pans_at_range_stay_within_the_parallax(seed):
    """The target 4 m ahead seen through the wrong joint zeros: whatever depth the wide pair
    makes of it — 37 m, or none — the narrow images have it within 10 px, the wide→narrow
    parallax of the depth error (the README's model-error section has the physics)."""
    from qp_gaze.experiment import run_experiment

    res = run_experiment(TASKS / "default.yaml", [
        "sim.kind=mujoco", "perception.mode=projected", "model_errors.joint_offset_deg=1",
        f"model_errors.seed={seed}", "scenario.position_m=[4.095,0.0,1.62]",
        "run.duration_s=3.0", "run.settle_s=2.0"], mode="qp")
    s = res.system
    pans = [s.model.index(j) for j in ("left_eye_pan", "right_eye_pan")]
    np.testing.assert_allclose(np.rad2deg(s.sim.joint_offset[pans]), PAN_OFFSETS_DEG[seed],
                               atol=0.01)  # the head this test is about
    assert res.summary["perception_ticks"] == {"seen": 300}
    for cam in ("left_narrow", "right_narrow"):
        err = res.summary["pixel_error"][cam]
        assert err["not_in_image_ticks"] == 0
        assert err["max_px"] <= FAR_AT_RANGE_PX[seed], (cam, err)


def test_each_perturbation_is_within_its_stated_size_and_uses_it():
    """Element by element, against the nominal MuJoCo model: every body moved by ≤ 3 mm per
    axis, every joint zero by ≤ 1°, every camera turned in its mount by ≤ √3·1° (three turns
    of ≤ 1°; first order); and the largest of each close to its size (so that an error drawn
    too large, or not at all, shows)."""
    import mujoco

    nominal = build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco"])).sim.model
    s = build(load_config(TASKS / "default.yaml", ERRS))
    m = s.sim.model
    robot = [b for b in range(1, m.nbody) if m.body_mocapid[b] < 0]
    shift = np.abs(m.body_pos[robot] - nominal.body_pos[robot])
    assert np.max(shift) <= 3e-3 + 1e-12 and np.max(shift) > 0.9 * 3e-3, np.max(shift)
    off = np.abs(s.sim.joint_offset)
    assert np.max(off) <= np.deg2rad(1) + 1e-12 and np.max(off) > 0.5 * np.deg2rad(1)
    turns = []
    for c in range(m.ncam):
        dq = np.zeros(4)
        mujoco.mju_negQuat(dq, nominal.cam_quat[c])
        rel = np.zeros(4)
        mujoco.mju_mulQuat(rel, dq, m.cam_quat[c])
        turns.append(2 * np.arccos(min(1.0, abs(rel[0]))))
    assert max(turns) <= np.sqrt(3) * np.deg2rad(1) * 1.001 and min(turns) > np.deg2rad(0.2)
