"""The robot files in robots/: generated and up to date, and URDF (pinocchio) and MJCF
(MuJoCo) describing the same robot: kinematics, camera frames, limits, inertias."""

from __future__ import annotations

import importlib.util
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"
FLIP = np.diag([1.0, -1.0, -1.0])  # optical frame -> MuJoCo camera frame
N_SAMPLES = 250

# The intrinsics the robot READMEs state (horizontal FOV [deg]), 640x480, square pixels.
CAMERAS = {
    "foveated_head": {"left_narrow": 22.0, "left_wide": 80.0,
                      "right_narrow": 22.0, "right_wide": 80.0},
    "pan_tilt": {"camera": 60.0},
}
JOINTS = {
    "foveated_head": ["neck_pitch", "neck_roll", "neck_yaw", "head_pitch", "eye_tilt",
                      "left_eye_pan", "right_eye_pan"],
    "pan_tilt": ["mast_lift", "pan", "tilt"],
}


def _load_generator():
    spec = importlib.util.spec_from_file_location("robots_generate", ROBOTS_DIR / "generate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def generator():
    return _load_generator()


class Models:
    def __init__(self, name: str):
        self.name = name
        self.urdf = ROBOTS_DIR / name / "head.urdf"
        self.pin = pin.buildModelFromUrdf(str(self.urdf))
        self.pdata = self.pin.createData()
        self.mj = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / name / "scene.xml"))
        self.mdata = mujoco.MjData(self.mj)
        self.joints = [n for n in self.pin.names[1:]]

    def set(self, q: dict[str, float]) -> None:
        qp = pin.neutral(self.pin)
        self.mdata.qpos[:] = self.mj.qpos0
        for name, value in q.items():
            qp[self.pin.joints[self.pin.getJointId(name)].idx_q] = value
            self.mdata.qpos[self.mj.joint(name).qposadr[0]] = value
        pin.framesForwardKinematics(self.pin, self.pdata, qp)
        mujoco.mj_kinematics(self.mj, self.mdata)
        mujoco.mj_camlight(self.mj, self.mdata)

    def pin_frame(self, name: str) -> pin.SE3:
        assert self.pin.existFrame(name), name
        return self.pdata.oMf[self.pin.getFrameId(name)]

    def mj_camera(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        cam = self.mj.camera(name).id
        return self.mdata.cam_xpos[cam].copy(), self.mdata.cam_xmat[cam].reshape(3, 3).copy()

    def limits(self, name: str) -> tuple[float, float]:
        j = self.pin.joints[self.pin.getJointId(name)]
        return (float(self.pin.lowerPositionLimit[j.idx_q]),
                float(self.pin.upperPositionLimit[j.idx_q]))


@pytest.fixture(scope="module", params=sorted(CAMERAS))
def models(request) -> Models:
    return Models(request.param)


def _angle(R: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R)))


def test_generated_files_are_up_to_date(generator):
    stale = generator.stale_files()
    assert stale == [], f"stale robot files, run `python robots/generate.py`: {stale}"


def test_head_xml_loads_standalone(models):
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / models.name / "head.xml"))
    # the scene adds no degrees of freedom (target, occluder, calibration board: mocap)
    assert m.nq == models.mj.nq
    assert m.nmocap == 0 and models.mj.nmocap == 3


def test_contacts_are_off_and_nothing_could_collide(models):
    """The scene disables the collision pass, which loses nothing: no two geoms of it could
    collide anyway (every pair fails MuJoCo's contype/conaffinity test, or both are static)."""
    m = models.mj
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.npair == 0
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            static = m.geom_bodyid[a] == 0 and m.geom_bodyid[b] == 0
            compatible = (m.geom_contype[a] & m.geom_conaffinity[b]) or (
                m.geom_contype[b] & m.geom_conaffinity[a])
            assert static or not compatible, (m.geom(a).name, m.geom(b).name)


def test_joint_names_and_order(models):
    assert models.joints == JOINTS[models.name]
    mj_names = [models.mj.joint(i).name for i in range(models.mj.njnt)]
    assert mj_names == JOINTS[models.name]


def test_camera_poses_agree_over_random_configurations(models):
    rng = np.random.default_rng(20240607)
    worst_p = worst_r = 0.0
    for _ in range(N_SAMPLES):
        q = {n: rng.uniform(*models.limits(n)) for n in models.joints}
        models.set(q)
        for cam in CAMERAS[models.name]:
            oMf = models.pin_frame(cam)
            p, R = models.mj_camera(cam)
            worst_p = max(worst_p, float(np.linalg.norm(p - oMf.translation)))
            worst_r = max(worst_r, _angle(oMf.rotation.T @ R @ FLIP))
            # the camera body carries the optical frame itself
            body = models.mj.body(cam).id
            bR = models.mdata.xmat[body].reshape(3, 3)
            worst_p = max(worst_p, float(np.linalg.norm(models.mdata.xpos[body] - p)))
            worst_r = max(worst_r, _angle(oMf.rotation.T @ bR))
    assert worst_p <= 1e-9, worst_p
    assert worst_r <= 1e-9, worst_r


def test_all_link_frames_agree(models):
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = {n: rng.uniform(*models.limits(n)) for n in models.joints}
        models.set(q)
        for i in range(1, models.mj.nbody):
            name = models.mj.body(i).name
            if name in ("target", "occluder", "calibration_board"):
                continue
            oMf = models.pin_frame(name)
            R = models.mdata.xmat[i].reshape(3, 3)
            assert np.linalg.norm(models.mdata.xpos[i] - oMf.translation) <= 1e-9, name
            assert _angle(oMf.rotation.T @ R) <= 1e-9, name


def test_limits_damping_and_actuators_agree(models):
    m, pm = models.mj, models.pin
    urdf = ET.parse(models.urdf).getroot()
    for name in models.joints:
        j = pm.joints[pm.getJointId(name)]
        lo, hi = models.limits(name)
        vel = float(pm.velocityLimit[j.idx_v])
        effort = float(pm.effortLimit[j.idx_v])
        damping = float(pm.damping[j.idx_v])
        xml_joint = urdf.find(f"joint[@name='{name}']")
        assert float(xml_joint.find("dynamics").get("damping")) == damping
        jm = m.joint(name)
        assert tuple(jm.range) == (lo, hi)
        assert m.jnt_limited[jm.id] == 1
        assert m.dof_damping[jm.dofadr[0]] == damping
        assert 0 < m.dof_armature[jm.dofadr[0]] <= 1.0
        assert tuple(m.jnt_actfrcrange[jm.id]) == (-effort, effort)
        assert m.jnt_actfrclimited[jm.id] == 1
        pos, velo = m.actuator(f"{name}_pos"), m.actuator(f"{name}_vel")
        assert m.actuator_trnid[pos.id, 0] == jm.id and m.actuator_trnid[velo.id, 0] == jm.id
        # the position servo: its activation is the set-point, integrated from ctrl = its rate
        # and clamped to the joint range; actearly: a step's force uses the step's end value
        assert m.actuator_dyntype[pos.id] == mujoco.mjtDyn.mjDYN_INTEGRATOR
        assert m.actuator_actlimited[pos.id] and tuple(pos.actrange) == (lo, hi)
        assert m.actuator_actearly[pos.id] and not m.actuator_ctrllimited[pos.id]
        assert tuple(velo.ctrlrange) == (-vel, vel)
        kp, kv = pos.gainprm[0], velo.gainprm[0]
        assert kp > 0 and pos.biasprm[1] == -kp and pos.biasprm[2] == 0.0  # position, kv 0
        assert pos.biasprm[0] == 0.0 and m.actuator_gaintype[pos.id] == 0
        assert kv > 0 and velo.biasprm[2] == -kv and velo.biasprm[1] == 0.0  # velocity
    assert m.nu == 2 * len(models.joints)


def test_stated_limits_foveated_head():
    models = Models("foveated_head")
    expect = {"neck_pitch": (0.7, 2.5), "neck_roll": (0.5, 2.5), "neck_yaw": (1.2, 2.5),
              "head_pitch": (0.5, 2.5), "eye_tilt": (0.6, 6.0), "left_eye_pan": (0.8, 6.0),
              "right_eye_pan": (0.8, 6.0)}
    pm = models.pin
    for name, (limit, speed) in expect.items():
        assert models.limits(name) == (-limit, limit)
        assert pm.velocityLimit[pm.joints[pm.getJointId(name)].idx_v] == speed


def test_stated_limits_pan_tilt():
    models = Models("pan_tilt")
    assert models.limits("mast_lift") == (0.0, 0.3)
    assert models.limits("pan") == (-2.5, 2.5)
    assert models.limits("tilt") == (-1.0, 1.0)
    pm = models.pin
    assert pm.joints[pm.getJointId("mast_lift")].shortname() == "JointModelPZ"
    for name in ("pan", "tilt"):
        assert pm.velocityLimit[pm.joints[pm.getJointId(name)].idx_v] == 3.0


def test_inertias_agree(models):
    """Each pinocchio joint body (with its fixed children merged) equals the MuJoCo bodies
    welded to that joint's body: mass, centre of mass and rotational inertia (world, q=0)."""
    m, d, pm = models.mj, models.mdata, models.pin
    models.set({})
    for name in models.joints:
        jid = pm.getJointId(name)
        Y = models.pdata.oMi[jid].act(pm.inertias[jid])
        body = m.jnt_bodyid[m.joint(name).id]
        group = [b for b in range(m.nbody) if m.body_weldid[b] == body]
        mass = sum(m.body_mass[b] for b in group)
        com = sum(m.body_mass[b] * d.xipos[b] for b in group) / mass
        inertia = np.zeros((3, 3))
        for b in group:
            R = d.ximat[b].reshape(3, 3)
            r = d.xipos[b] - com
            inertia += R @ np.diag(m.body_inertia[b]) @ R.T
            inertia += m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
        assert abs(Y.mass - mass) <= 1e-9, name
        assert np.linalg.norm(Y.lever - com) <= 1e-9, name
        assert np.abs(Y.inertia - inertia).max() <= 1e-9, name


def test_masses_are_realistic():
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / "foveated_head" / "head.xml"))
    mass = {m.body(i).name: float(m.body_mass[i]) for i in range(m.nbody)}
    assert mass["base_link"] > 20.0
    assert 1.5 <= mass["head"] <= 2.5
    for side in ("left", "right"):
        eye = mass[f"{side}_eye"] + mass[f"{side}_narrow"] + mass[f"{side}_wide"]
        assert 0.03 <= eye <= 0.08


def test_camera_intrinsics(models):
    for cam, hfov in CAMERAS[models.name].items():
        fx = 320.0 / math.tan(math.radians(hfov) / 2)
        c = models.mj.camera(cam)
        assert tuple(models.mj.cam_resolution[c.id]) == (640, 480)
        assert abs(c.fovy[0] - math.degrees(2 * math.atan(240.0 / fx))) <= 1e-9
    if models.name == "foveated_head":
        fx_narrow = 320.0 / math.tan(math.radians(11.0))
        fx_wide = 320.0 / math.tan(math.radians(40.0))
        assert abs(fx_narrow - 1646.3) < 0.05 and abs(fx_wide - 381.4) < 0.05
        readme = (ROBOTS_DIR / "foveated_head" / "README.md").read_text(encoding="utf-8")
        assert "1646.3" in readme and "381.4" in readme


def test_optical_axes_at_zero(models):
    models.set({})
    for cam in CAMERAS[models.name]:
        R = models.pin_frame(cam).rotation
        assert np.allclose(R, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12), cam
        # MuJoCo camera looks along its -z
        _, Rm = models.mj_camera(cam)
        assert np.allclose(-Rm[:, 2], [1, 0, 0], atol=1e-12), cam


def test_foveated_camera_layout_at_zero():
    models = Models("foveated_head")
    models.set({})
    p = {c: models.pin_frame(c).translation for c in CAMERAS["foveated_head"]}
    for side in ("left", "right"):
        assert np.allclose(p[f"{side}_wide"] - p[f"{side}_narrow"], [0, 0, 0.018], atol=1e-12)
    assert np.allclose(p["left_narrow"] - p["right_narrow"], [0, 0.09, 0], atol=1e-12)
    assert np.allclose(p["left_wide"] - p["right_wide"], [0, 0.09, 0], atol=1e-12)
    assert np.allclose(p["left_narrow"], [0.095, 0.045, 1.62], atol=1e-12)
    # neck base at (0, 0, 1.3); target 1 m in front of the eyes at eye height
    assert np.allclose(models.pdata.oMi[models.pin.getJointId("neck_pitch")].translation,
                       [0, 0, 1.3], atol=1e-12)
    eye = models.pdata.oMi[models.pin.getJointId("left_eye_pan")].translation
    target = models.mj.body("target")
    assert np.allclose(target.pos, [eye[0] + 1.0, 0.0, eye[2]], atol=1e-12)
    geom = models.mj.geom("target")
    assert geom.size[0] == 0.03 and geom.contype[0] == 0 and geom.conaffinity[0] == 0
    assert tuple(geom.rgba) == (1.0, 0.0, 0.0, 1.0)


def test_positive_pitch_looks_down():
    models = Models("foveated_head")
    for joint in ("neck_pitch", "head_pitch", "eye_tilt"):
        models.set({joint: 0.3})
        axis = models.pin_frame("left_narrow").rotation[:, 2]
        assert axis[2] < -0.2, joint
    models.set({"left_eye_pan": 0.3})  # +z rotation: the left eye looks left
    assert models.pin_frame("left_narrow").rotation[1, 2] > 0.2


def test_check_mode_detects_stale_file(generator, tmp_path, monkeypatch):
    """--check must fail when a generated file differs (here: a redirected copy)."""
    files = generator.generated_files()
    first = next(iter(files))
    fake = tmp_path / first.name
    fake.write_text(files[first] + "<!-- edited -->\n", encoding="utf-8")
    monkeypatch.setattr(generator, "generated_files", lambda: {fake: files[first]})
    assert generator.stale_files() == [fake]
    assert generator.main(["--check"]) == 1


def _robot_yaml(name: str) -> dict:
    import yaml

    return yaml.safe_load((ROBOTS_DIR / name / "qp_gaze.yaml").read_text(encoding="utf-8"))


def test_qp_gaze_yaml_intrinsics_are_the_mjcf_cameras(models):
    """Each camera of qp_gaze.yaml is the MJCF camera: fy = (h/2)/tan(fovy/2), square pixels,
    the principal point in the middle, the MJCF's resolution."""
    cams = _robot_yaml(models.name)["cameras"]
    assert sorted(cams) == sorted(CAMERAS[models.name])
    for name, c in cams.items():
        cam = models.mj.camera(name)
        w, h = (int(x) for x in models.mj.cam_resolution[cam.id])
        fy = (h / 2) / math.tan(math.radians(float(cam.fovy[0])) / 2)
        assert (c["width"], c["height"]) == (w, h), name
        assert c["fy"] == pytest.approx(fy, rel=1e-12) and c["fx"] == c["fy"], name
        assert (c["cx"], c["cy"]) == (w / 2, h / 2), name


def _joint_mass_matrices(m, d, names: list[str], seed: int):
    """|M| over the joints ``names`` (their mass matrix's entries' magnitudes) in N_SAMPLES
    configurations drawn uniformly inside the joint ranges (seeded apart from the
    generator's samples)."""
    rng = np.random.default_rng(seed)
    dof = np.array([m.joint(n).dofadr[0] for n in names])
    M = np.zeros((m.nv, m.nv))
    for _ in range(N_SAMPLES):
        d.qpos[:] = m.qpos0
        for n in names:
            j = m.joint(n).id
            d.qpos[m.jnt_qposadr[j]] = rng.uniform(*m.jnt_range[j])
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        yield np.abs(M[np.ix_(dof, dof)])


def test_qp_gaze_yaml_servo_figures_are_the_mjcf_servos(models):
    """The braking deceleration a of qp_gaze.yaml is what the MJCF's servos can give all at
    once: in every configuration (sampled here apart from the generator's samples) each joint's
    effort limit less its damping force at full speed covers Σ_j |M_ij|·a_j — and it is not
    far below that (one joint's constraint nearly binds); the servo lag is (kv + damping)/kp
    of the MJCF's actuators, rounded up."""
    robot = _robot_yaml(models.name)
    m, d = models.mj, models.mdata
    names = JOINTS[models.name]
    assert sorted(robot["deceleration_rad_s2"]) == sorted(names)
    assert sorted(robot["servo_lag_s"]) == sorted(names)
    dof = np.array([m.joint(n).dofadr[0] for n in names])
    a = np.array([robot["deceleration_rad_s2"][n] for n in names])
    speed = np.array([m.actuator(f"{n}_vel").ctrlrange[1] for n in names])
    effort = np.array([m.jnt_actfrcrange[m.joint(n).id, 1] for n in names]) - \
        m.dof_damping[dof] * speed
    need = np.zeros(len(names))
    for A in _joint_mass_matrices(m, d, names, seed=11):
        need = np.maximum(need, A @ a)
    assert np.all(need <= effort * 1.001), (need, effort)
    assert np.max(need / effort) >= 0.97
    for n, j in zip(names, dof, strict=True):
        kp = float(m.actuator(f"{n}_pos").gainprm[0])
        kv = float(m.actuator(f"{n}_vel").gainprm[0])
        lag = (kv + float(m.dof_damping[j])) / kp
        assert lag * (1 - 1e-12) <= robot["servo_lag_s"][n] <= lag * 1.01, n


def test_qp_gaze_yaml_servo_deflections_cover_the_coupling_torques(models):
    """servo_deflection_rad is how far the others' accelerations at their deceleration figures
    (Σ_{j≠i} |M_ij|·a_j, worst signs) can push a joint's servo holding still: that torque over
    kp, times the total variation of the servo's step response (1 when overdamped) — in every
    configuration (sampled here apart from the generator's samples), and not far above the
    largest (the figure is the bound, not a guess)."""
    robot = _robot_yaml(models.name)
    m, d = models.mj, models.mdata
    names = JOINTS[models.name]
    assert sorted(robot["servo_deflection_rad"]) == sorted(names)
    dof = np.array([m.joint(n).dofadr[0] for n in names])
    a = np.array([robot["deceleration_rad_s2"][n] for n in names])
    kp = np.array([float(m.actuator(f"{n}_pos").gainprm[0]) for n in names])
    c = np.array([float(m.actuator(f"{n}_vel").gainprm[0]) for n in names]) + m.dof_damping[dof]
    figure = np.array([robot["servo_deflection_rad"][n] for n in names])
    worst = np.zeros(len(names))
    for A in _joint_mass_matrices(m, d, names, seed=12):
        torque = A @ a - np.diag(A) * a
        zeta = c / (2.0 * np.sqrt(kp * np.diag(A)))
        r = np.array([math.exp(-math.pi * z / math.sqrt(1.0 - z * z)) if z < 1.0 else 0.0
                      for z in zeta])
        worst = np.maximum(worst, torque / kp * (1.0 + r) / (1.0 - r))
    assert np.all(worst <= figure * 1.001), (worst, figure)
    big = worst > 1e-4  # (the figures of joints nothing pushes are round-off)
    assert np.all(worst[big] >= 0.9 * figure[big]), (worst, figure)
