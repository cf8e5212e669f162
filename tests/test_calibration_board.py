"""The calibration chessboard: its geometry, the board in the MuJoCo scene, corner detection
and its numbering, and the simulated cameras' intrinsics errors."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np
import pytest

from qp_gaze.calibration.board import Board
from qp_gaze.calibration.capture import FACING, Shot, SimRig
from qp_gaze.calibration.detect import detect
from qp_gaze.calibration.geometry import compose, rot_x, rot_z
from qp_gaze.camera import project
from qp_gaze.config import load_config
from qp_gaze.sim.model_errors import ModelErrors
from qp_gaze.sim.mujoco import MujocoSim
from qp_gaze.system import build_model
from tests.conftest import TASKS

BOARD = Board()


def test_board_geometry_and_printable_files():
    X = BOARD.object_points()
    assert X.shape == (54, 3) and np.all(X[:, 2] == 0)
    assert np.allclose(X[1] - X[0], [0.012, 0, 0])  # along a row: +x
    assert np.allclose(X[9] - X[0], [0, -0.012, 0])  # next row: down (−y)
    assert np.allclose(X.mean(axis=0), 0)
    img = cv2.imdecode(np.frombuffer(BOARD.png(8), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (9 * 8, 12 * 8)  # 10 × 7 squares + a one-square border
    assert img[8 + 4, 8 + 4] == 0 and img[8 + 4, 8 + 12] == 255  # outside corner 0: black
    assert img[8 + 6 * 8 + 4, 8 + 9 * 8 + 4] == 255  # outside the last corner: white
    assert 'width="144.000mm"' in BOARD.svg() and BOARD.svg().count("<rect") == 1 + 35
    with pytest.raises(ValueError, match="half a turn"):
        Board(cols=8, rows=6)


@pytest.fixture(scope="module")
def head():
    cfg = load_config(TASKS / "default.yaml")
    model = build_model(cfg)
    n = model.n_joints
    sim = MujocoSim(cfg.robot.mjcf, model.joint_names, model.lower[:n], model.upper[:n],
                    500.0, 100.0, errors=ModelErrors(focal_pct=2.0, principal_px=5.0, seed=3))
    yield model, sim
    sim.close()


def _truth(sim, cam: str, pose) -> np.ndarray:
    R, p = sim.camera_pose(cam)
    K = sim.camera_intrinsics(cam)
    return np.array([project(K, R, p, pose[0] @ x + pose[1], False)
                     for x in BOARD.object_points()])


@pytest.mark.parametrize("roll_deg", [10.0, 190.0])
def test_board_renders_where_it_is_and_is_numbered_from_its_black_corner(head, roll_deg):
    """In front of each camera of a head with intrinsics errors, upright and upside down,
    tilted 23°: every corner within 0.02 px of the true projection (true intrinsics; qp_gaze
    pixels) once the board is aligned with the image (the detector alone: 0.03–0.2 px),
    corner 0 at the same board point."""
    model, sim = head
    q = np.zeros(model.n_joints)
    sim.reset(q)
    for cam, d in (("left_narrow", 0.55), ("left_wide", 0.2)):
        T_wc = sim.camera_pose(cam)
        T_cb = (rot_z(np.deg2rad(roll_deg)) @ FACING @ rot_x(0.4), np.array([0.004, 0.0, d]))
        pose = compose(T_wc, T_cb)
        img = SimRig(sim).images(Shot("board", 0, q, (cam,), pose))[cam]
        corners = detect(img, BOARD, 16.0 if "wide" in cam else None)
        assert corners is not None and corners.aligned
        err = np.linalg.norm(corners.uv - _truth(sim, cam, pose), axis=1)
        assert err.max() < 0.02, (cam, err.max())
        raw = detect(img, BOARD, 16.0 if "wide" in cam else None, align_board=False)
        assert not raw.aligned and raw.uv == pytest.approx(corners.uv, abs=0.25)


UNEVEN = {  # case: camera, board in the camera (optical frame), image axis made brighter
    "brighter along x": ("left_narrow", (rot_z(0.17) @ FACING @ rot_x(0.4), [0.004, 0, 0.55]), 1),
    "brighter along y": ("left_narrow", (rot_z(0.17) @ FACING @ rot_x(0.4), [0.004, 0, 0.55]), 0),
    "off the edge": ("left_narrow", (FACING @ rot_x(0.3), [0.05, 0.03, 0.55]), None),
    "small in a wide image": ("left_wide", (rot_z(0.17) @ FACING @ rot_x(0.4), [0.004, 0, 0.6]), 0),
}


@pytest.mark.parametrize("case", list(UNEVEN))
def test_a_board_lit_unevenly_or_cut_by_the_edge_is_aligned_as_well(head, case):
    """The scene's lights make a board ≈ 0.5 % brighter per 100 px down a narrow image, which
    against a flat template put the narrow principal points 0.5 px off (align.py, Shading).
    Renders made 5 % brighter per 100 px along x or y (in a narrow image, and in a wide one
    where the board's squares are 11 px), and a card that runs out of the image (its border
    and the template's edge beyond the right and bottom edges, which the shading fit must not
    take for black): every corner within 0.011 px of the truth (0.004–0.008 px; a flat
    template: 0.015–0.037 px; the shading fitted over the pixels outside the image: 0.09 px,
    and across the squares' edges, in the wide image: 0.014 px)."""
    model, sim = head
    q = np.zeros(model.n_joints)
    sim.reset(q)
    cam, (R, p), axis = UNEVEN[case]
    pose = compose(sim.camera_pose(cam), (R, np.array(p, float)))
    img = SimRig(sim).images(Shot("board", 0, q, (cam,), pose))[cam].astype(float)
    if axis is not None:  # image axis: 0 rows (y), 1 columns (x)
        ramp = 1.0 + 0.05 * (np.indices(img.shape[:2])[axis] - img.shape[axis] / 2) / 100
        img = img * ramp[..., None]
    corners = detect(np.clip(np.round(img), 0, 255).astype(np.uint8), BOARD,
                     16.0 if "wide" in cam else None)
    assert corners is not None and corners.aligned
    truth = _truth(sim, cam, pose)
    if case == "off the edge":
        assert truth[:, 0].max() > 600 and truth[:, 1].max() > 400  # near both edges
    err = np.linalg.norm(corners.uv - truth, axis=1)
    assert err.max() < 0.011, err.max()


def test_an_alignment_that_moved_the_grid_or_found_no_board_is_refused(head):
    """align() keeps nothing it cannot trust: a start a third of a square off (it converges
    back onto the board, further than MAX_SHIFT_SQUARES from where it started), an image so
    noisy that the best alignment correlates at ≈ 0.7 (< MIN_CORRELATION) and an image
    without a board give None; detect() then keeps the detector's corners."""
    from qp_gaze.calibration.align import align
    from qp_gaze.calibration.detect import square_px, to_gray

    model, sim = head
    q = np.zeros(model.n_joints)
    sim.reset(q)
    pose = compose(sim.camera_pose("left_narrow"), (FACING @ rot_x(0.3), np.array([0, 0, 0.5])))
    gray = to_gray(SimRig(sim).images(Shot("board", 0, q, ("left_narrow",), pose))
                   ["left_narrow"])
    good = detect(gray, BOARD, align_board=False).uv - 0.5  # OpenCV pixels
    side = square_px(good.astype(np.float32), BOARD)
    assert align(gray, good, BOARD, side) is not None
    assert align(gray, good + np.array([side / 3, 0.0]), BOARD, side) is None
    noisy = np.random.default_rng(0).normal(gray.astype(float), 120.0)
    assert align(np.clip(noisy, 0, 255).astype(np.uint8), good, BOARD, side) is None
    assert align(np.full_like(gray, 128), good, BOARD, side) is None


def test_intrinsics_errors_change_what_mujoco_renders(head):
    """Focal ±2 %, principal point ±5 px: the sim reports them, and they are what it renders
    (checked above against the corners); a sim without them renders the nominal camera."""
    model, sim = head
    for cam, nominal in model.cameras.items():
        true = sim.camera_intrinsics(cam)
        assert abs(true.fx / nominal.fx - 1) <= 0.02 + 1e-12 and true.fx != nominal.fx
        assert true.fy / true.fx == pytest.approx(1.0)  # one lens error, square pixels
        assert 0 < max(abs(true.cx - 320), abs(true.cy - 240)) <= 5.0 + 1e-9
    plain = MujocoSim(sim_model_path(), model.joint_names, sim.lower, sim.upper, 500.0, 100.0)
    K = plain.camera_intrinsics("left_narrow")
    assert (K.fx, K.cx, K.cy) == pytest.approx((model.cameras["left_narrow"].fx, 320, 240))
    plain.close()


def sim_model_path():
    return load_config(TASKS / "default.yaml").robot.mjcf


def test_a_view_without_the_whole_board_finds_nothing(head):
    model, sim = head
    q = np.zeros(model.n_joints)
    sim.reset(q)
    T_wc = sim.camera_pose("left_narrow")
    pose = compose(T_wc, (FACING, np.array([0.09, 0.0, 0.5])))  # half out of the image
    img = SimRig(sim).images(Shot("board", 0, q, ("left_narrow",), pose))["left_narrow"]
    assert detect(img, BOARD) is None
    assert detect(np.zeros((480, 640, 3), np.uint8), BOARD) is None


def test_set_intrinsics_reads_back_the_same(head):
    """set_camera_intrinsics and camera_intrinsics are inverse (the renders above check that
    camera_intrinsics is what MuJoCo draws)."""
    from qp_gaze.camera import PinholeCamera
    from qp_gaze.sim.model_errors import camera_intrinsics, set_camera_intrinsics

    _, sim = head
    m = sim.model
    cam = m.camera("right_wide").id
    saved = (m.cam_sensorsize[cam].copy(), m.cam_intrinsic[cam].copy())
    want = PinholeCamera(640, 480, 390.5, 389.25, 323.75, 236.5)
    set_camera_intrinsics(m, cam, want)
    got = camera_intrinsics(m, cam)
    m.cam_sensorsize[cam], m.cam_intrinsic[cam] = saved
    assert (got.fx, got.fy, got.cx, got.cy) == pytest.approx((390.5, 389.25, 323.75, 236.5),
                                                             abs=1e-4)
