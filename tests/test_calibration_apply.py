"""A calibration file applied by HeadModel: zero offsets as placements turned about the joint
axis, origin corrections, calibrated intrinsics, virtual links through the image centre, the
file's round trip — and the simulation's truth used where the truth belongs."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from qp_gaze.calibration.apply import Calibration, centre_ray, vertical_disparity_rad
from qp_gaze.calibration.geometry import angle_between, exp_so3
from qp_gaze.camera import PinholeCamera, project
from qp_gaze.config import load_config
from qp_gaze.errors import ConfigError
from qp_gaze.kernels.chain import Chain
from qp_gaze.loop import Loop
from qp_gaze.metrics import summarise
from qp_gaze.model import HeadModel
from qp_gaze.system import build
from tests.conftest import HEADS, TASKS


def _model(robot: str, cal: Calibration | None) -> HeadModel:
    cfg = load_config(HEADS[robot])
    return HeadModel.from_config(cfg.robot, cfg.limits, calibration=cal)


def _cal(robot: str, **kw) -> Calibration:
    return Calibration.from_parts(robot, kw.get("cameras", {}), kw.get("zero", {}),
                                  kw.get("origin", {}))


@pytest.mark.parametrize(("robot", "joint"), [("foveated_head", "neck_yaw"),
                                              ("foveated_head", "left_eye_pan"),
                                              ("pan_tilt", "tilt")])
def test_zero_offset_makes_the_model_read_true_angles(robot, joint):
    """M_cal(q) = M_nominal(q + δ·e_joint) for every camera, at random q; the limits stay
    where the encoder reads them."""
    delta = 0.013
    nominal, cal = _model(robot, None), _model(robot, _cal(robot, zero={joint: delta}))
    assert np.array_equal(cal.lower, nominal.lower) and np.array_equal(cal.upper, nominal.upper)
    rng = np.random.default_rng(0)
    i = nominal.index(joint)
    for _ in range(20):
        q = nominal.random_configuration(rng, 0.05)
        shifted = q.copy()
        shifted[i] += delta
        cal.update(q)
        nominal.update(shifted)
        for c in nominal.cameras:
            Rc, pc = cal.camera_pose(c)
            Rn, pn = nominal.camera_pose(c)
            assert np.linalg.norm(pc - pn) < 1e-12 and angle_between(Rc, Rn) < 1e-9


def test_zero_offset_turns_the_placement_after_its_correction():
    """placement' = placement·Exp(ω)·R_axis(δ): with an origin rotation on the same joint the
    zero still acts as a shift of the reading (not R_axis(δ)·placement·Exp(ω))."""
    w = (np.zeros(3), np.array([0.02, -0.015, 0.01]))
    a = _model("foveated_head", _cal("foveated_head", origin={"neck_yaw": w}))
    b = _model("foveated_head", _cal("foveated_head", origin={"neck_yaw": w},
                                     zero={"neck_yaw": 0.03}))
    q = a.rest.copy()
    q[a.index("neck_roll")] = 0.2
    shifted = q.copy()
    shifted[a.index("neck_yaw")] += 0.03
    a.update(shifted)
    b.update(q)
    Ra, pa = a.camera_pose("right_wide")
    Rb, pb = b.camera_pose("right_wide")
    assert np.linalg.norm(pa - pb) < 1e-12 and angle_between(Ra, Rb) < 1e-9


def test_origin_correction_moves_and_turns_the_camera_mount():
    t, w = np.array([0.001, -0.002, 0.0005]), np.array([0.004, -0.01, 0.002])
    nominal = _model("foveated_head", None)
    cal = _model("foveated_head", _cal("foveated_head", origin={"left_wide_joint": (t, w)}))
    q = nominal.rest.copy()
    nominal.update(q)
    cal.update(q)
    R_eye, p_eye = nominal.pin_data.oMf[nominal.pin_model.getFrameId("left_eye")].rotation, \
        nominal.pin_data.oMf[nominal.pin_model.getFrameId("left_eye")].translation
    Rn, pn = nominal.camera_pose("left_wide")
    Rc, pc = cal.camera_pose("left_wide")
    assert np.allclose(pc, pn + R_eye @ t, atol=1e-12)
    assert angle_between(Rc, Rn @ exp_so3(w)) < 1e-9
    # the other cameras do not move
    assert np.allclose(cal.camera_pose("left_narrow")[1], nominal.camera_pose("left_narrow")[1])
    del p_eye


def test_compiled_chain_reads_the_calibrated_model():
    cal = _model("foveated_head", _cal("foveated_head", zero={"eye_tilt": 0.02},
                                       origin={"left_eye_pan": (np.array([0.0, 0.002, 0.001]),
                                                                np.zeros(3))}))
    chain = Chain.from_pinocchio(cal.pin_model, {n: i for i, n in enumerate(cal.names)},
                                 cal.tip_frame_ids)
    x, J = np.empty(6), np.empty((6, cal.nq))
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = cal.random_configuration(rng)
        cal.update(q)
        chain.tips_jacobian(q, x, J)
        assert np.max(np.abs(x - cal.tips())) < 1e-12
        assert np.max(np.abs(J - cal.tips_jacobian())) < 1e-12


def test_virtual_links_run_through_the_image_centre_not_the_principal_point():
    cams = {"left_narrow": PinholeCamera(640, 480, 1650.0, 1650.0, 323.5, 236.0),
            # the same elevation of the centre ray in both eyes: no vertical disparity
            "right_narrow": PinholeCamera(640, 480, 1640.0, 1640.0, 318.0,
                                          240.0 - 4.0 * 1640.0 / 1650.0)}
    cal = _model("foveated_head", _cal("foveated_head", cameras=cams))
    assert cal.cameras["left_narrow"] == cams["left_narrow"]
    cal.update(cal.rest)
    for k, e in enumerate(cal.eyes):
        uv = cal.project(e.narrow, cal.tip_position(k))
        assert np.allclose(uv, (320.0, 240.0), atol=1e-6), uv
        assert np.allclose(cal.virtual_axis(k), centre_ray(cams[e.narrow]))


def test_a_vertical_disparity_is_shared_by_the_eyes():
    """The right narrow camera turned 1° about its x axis: the centre rays make angles with
    the pan axes 1° apart, which no pan can change; the virtual links take the mean, so each
    eye's tip is half a degree (≈ 14 px) off its image centre, vertically, in opposite
    directions — and the two-eye task is feasible."""
    w = np.array([np.deg2rad(1.0), 0.0, 0.0])
    cal = _model("foveated_head", _cal("foveated_head",
                                       origin={"right_narrow_joint": (np.zeros(3), w)}))
    cal.update(cal.rest)
    v = [cal.project(e.narrow, cal.tip_position(k))[1] - 240.0 for k, e in enumerate(cal.eyes)]
    half = cal.cameras["right_narrow"].fy * np.tan(np.deg2rad(0.5))
    assert v[0] == pytest.approx(-v[1], abs=0.05)
    assert abs(v[0]) == pytest.approx(half, rel=0.01)


@pytest.mark.parametrize("deg", [0.3, 1.0, -0.4])
def test_the_vertical_disparity_is_measured_on_the_calibrated_urdf(deg):
    """compare's floor (f_y·tan(|Δ|/2)): Δ is the difference of the narrow cameras' turns
    about their x axes, whatever the rest of the head."""
    from pathlib import Path

    cfg = load_config(HEADS["foveated_head"])
    m = _model("foveated_head", None)
    cal = _cal("foveated_head", zero={"neck_pitch": 0.01, "left_eye_pan": -0.02},
               origin={"right_narrow_joint": (np.array([0.002, 0, 0]),
                                              np.array([np.deg2rad(deg), 0.0, 0.0])),
                       "left_narrow_joint": (np.zeros(3),
                                             np.array([np.deg2rad(0.3), 0.0, 0.0]))})
    text = cal.apply_to_urdf(Path(cfg.robot.urdf).read_text(encoding="utf-8"),
                             list(m.joint_names))
    delta = vertical_disparity_rad(text, [(e.name, e.narrow) for e in m.eyes], m.cameras)
    assert abs(delta) == pytest.approx(np.deg2rad(abs(deg - 0.3)), abs=1e-9)


def test_the_disparity_floor_is_half_the_disparity_a_point_needs():
    """compare's per-head floor: a narrow camera turned δ about its x axis leaves each eye
    f·tan(δ/2) off at every distance; one 3 mm higher along the pan axes, f·tan(h/(2d)) at
    d from the eyes — which no joint can remove (the points: straight ahead at the eyes'
    height, 0.3 and 4 m away)."""
    from qp_gaze.compare import disparity_floor_px

    cfg = load_config(HEADS["foveated_head"])
    pts = np.array([[0.395, 0.0, 1.62], [4.095, 0.0, 1.62]])
    d = pts[:, 0] - 0.095
    f = cfg.robot.cameras["right_narrow"].fy
    turned = _cal("foveated_head", origin={"right_narrow_joint": (
        np.zeros(3), np.array([np.deg2rad(1.0), 0.0, 0.0]))})
    raised = _cal("foveated_head", origin={"right_narrow_joint": (
        np.array([0.0, 0.0, 0.003]), np.zeros(3))})
    for p in pts:
        assert disparity_floor_px(cfg, turned, p) == pytest.approx(
            f * np.tan(np.deg2rad(0.5)), rel=0.01)
    for p, dist in zip(pts, d, strict=True):
        assert disparity_floor_px(cfg, raised, p) == pytest.approx(
            f * np.tan(0.003 / (2.0 * dist)), rel=0.02)
    assert disparity_floor_px(cfg, raised, pts) == pytest.approx(
        disparity_floor_px(cfg, raised, pts[0]))  # the worst point's


def test_calibration_file_round_trip(tmp_path):
    cal = _cal("foveated_head", cameras={"left_wide": PinholeCamera(640, 480, 380.0, 381.0,
                                                                    321.0, 239.0)},
               zero={"neck_roll": 0.01}, origin={"left_eye_pan": (np.array([1e-3, 0, 0]),
                                                                  np.array([0, 0, 2e-3]))})
    path = tmp_path / "calibration.yaml"
    cal.write(path, "# a header\n")
    back = Calibration.load(path)
    assert back.dump() == cal.dump()
    assert path.read_text().startswith("# a header\n")
    assert not list(tmp_path.glob(".*tmp*"))


@pytest.mark.parametrize(("text", "key", "message"), [
    ("format: other/1\n", "format", "expected 'qp_gaze.calibration/1'"),
    ("[1, 2]\n", "", "must be a mapping"),
    ("format: qp_gaze.calibration/1\nrobot: foveated_head\ncameras: {}\n"
     "joint_zero_offsets_rad: {neck_roll: 2.0}\njoint_origin_corrections: {}\n",
     "joint_zero_offsets_rad.neck_roll", "not a calibration correction"),
    ("format: qp_gaze.calibration/1\nrobot: foveated_head\ncameras: {}\n"
     "joint_zero_offsets_rad: {}\njoint_origin_corrections: {left_eye_pan: "
     "{translation_m: [0, 0], rotation_rad: [0, 0, 0]}}\n",
     "joint_origin_corrections.left_eye_pan.translation_m", "missing"),
])
def test_bad_calibration_files_are_named(tmp_path, text, key, message):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        Calibration.load(path)
    assert exc.value.file == str(path) and exc.value.key.startswith(key)
    assert message in exc.value.message


def test_other_image_size_is_refused():
    cal = _cal("foveated_head", cameras={"left_wide": PinholeCamera(320, 240, 190.0, 190.0,
                                                                    160.0, 120.0)})
    with pytest.raises(ConfigError, match="320 × 240 px, the robot's camera is 640 × 480"):
        _model("foveated_head", cal)


ERRS = ["sim.kind=mujoco", "perception.mode=projected", "model_errors.focal_pct=2",
        "model_errors.principal_px=5", "model_errors.seed=4", "run.duration_s=2.0",
        "run.settle_s=0.2"]


def test_the_truth_stays_with_the_simulated_cameras(tmp_path):
    """Intrinsics errors only: the projected pixels and the logged ground truth come from the
    simulated cameras; triangulated with the nominal intrinsics the target is off, with the
    true intrinsics as a calibration it is exact, and the narrow images are centred on
    (320, 240), not on the principal points — horizontally exactly; vertically the two
    principal points differ, which is a vertical disparity the eyes share (see above)."""
    nominal = build(load_config(TASKS / "default.yaml", ERRS))
    true = {c: nominal.sim.camera_intrinsics(c) for c in nominal.model.cameras}
    path = tmp_path / "calibration.yaml"
    _cal("foveated_head", cameras=true).write(path)
    results = {}
    for label, extra in (("nominal", []), ("calibrated", [f"calibration={path}"])):
        s = build(load_config(TASKS / "default.yaml", [*ERRS, *extra]))
        loop = Loop(s)
        loop.run()
        results[label] = (loop, s)
    loop, s = results["nominal"]
    assert np.linalg.norm(loop.estimate.r - loop.log.r[-1]) > 2e-3
    r = loop.log.r[-1]
    sim_uv = project(s.sim.camera_intrinsics("left_wide"), *s.sim.camera_pose("left_wide"), r)
    assert np.allclose(loop.log.uv[-1][loop.cameras.index("left_wide")], sim_uv, atol=1e-9)
    loop, s = results["calibrated"]
    assert np.linalg.norm(loop.estimate.r - loop.log.r[-1]) < 1e-6
    uv = loop.log.uv[-1]
    left, right = (uv[loop.cameras.index(c)] for c in ("left_narrow", "right_narrow"))
    assert abs(left[0] - 320.0) < 0.05 and abs(right[0] - 320.0) < 0.05
    assert abs((left[1] - 240.0) + (right[1] - 240.0)) < 0.05
    assert all(abs(true[c].cx - 320.0) > 0.5 for c in ("left_narrow", "right_narrow"))
    # the summary measures from the image centre, (320, 240)
    pix = summarise(loop.log, s.model, 1.8)["pixel_error"]
    for c, uv_c in (("left_narrow", left), ("right_narrow", right)):
        assert pix[c]["max_px"] == pytest.approx(np.hypot(uv_c[0] - 320, uv_c[1] - 240),
                                                 abs=0.02)


def test_load_config_validates_the_calibration_file(tmp_path):
    """Like every key: load_config alone (before anything is built) names the bad file."""
    bad = tmp_path / "calibration.yaml"
    bad.write_text("format: qp_gaze.calibration/1\nrobot: foveated_head\n")
    task = tmp_path / "t.yaml"
    task.write_text(f"base: {TASKS / 'default.yaml'}\ncalibration: calibration.yaml\n")
    with pytest.raises(ConfigError) as exc:
        load_config(task)
    assert exc.value.file == str(bad) and exc.value.message == "missing"
