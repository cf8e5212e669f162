"""Perception: segmentation, triangulation, the Kalman filter, and the whole pipeline against
MuJoCo renders (rendered vs projected vs truth), target loss, robots without wide cameras.

Measured on the foveated head at the rest pose (nominal model = sim), red sphere ρ = 30 mm, from
the wide-camera midpoint (0.095, 0, 1.638) m; error of the rendered triangulation vs the truth:

    d [m]      ahead      off-axis (+0.35, +0.2)   off-axis (−0.4, −0.25)
    0.3      2.8 mm       3.2 mm                   3.3 mm          (≈ 1.1 %: silhouette bias)
    0.5      1.6 mm       1.5 mm                   1.9 mm
    1.0      7.3 mm       1.3 mm                   2.4 mm
    2.0     19.0 mm       9.5 mm                   2.6 mm
    4.0      4.3 mm      38.3 mm                  51.2 mm          (28–36 px blobs)

i.e. ≤ 1.3 % of the distance everywhere; asserted: ≤ 2.5 %. Near the head the error is the
perspective bias of a sphere's silhouette (its centre lies outward of the projected sphere
centre, up to 2.6 px at 0.3 m off-axis); far away it is the pixel quantisation of a small blob
(0.1 px of an 8.6 px disparity at 4 m ≈ 1 %). Rendered pixels agree with the exact silhouette
centre within 0.25 px (measured ≤ 0.2 px) and with the projected (noise 0) pixels within that
plus the computed bias; projected triangulation recovers the truth to < 1e-8 m.
"""

from __future__ import annotations

import colorsys
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (before mujoco is imported)

import numpy as np
import pytest

from qp_gaze.camera import PinholeCamera, project
from qp_gaze.config import load_config
from qp_gaze.errors import ConfigError
from qp_gaze.perception import Perception, TargetFilter, hsv_mask, segment, triangulate
from qp_gaze.system import build, build_model

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "tasks" / "default.yaml"
RED_LOW, RED_HIGH = (340.0, 0.5, 0.2), (20.0, 1.0, 1.0)
BACKGROUND = (60, 70, 90)
TARGET_RADIUS_M = 0.03  # the mocap sphere of robots/foveated_head/scene.xml
WIDE_MID = np.array([0.095, 0.0, 1.638])  # midpoint of the wide cameras at rest [m]
DISTANCES = (0.3, 0.5, 1.0, 2.0, 4.0)
DIRECTIONS = {"ahead": (1.0, 0.0, 0.0), "left-up": (1.0, 0.35, 0.2),
              "right-down": (1.0, -0.4, -0.25)}
REL_ERROR_BOUND = 0.025  # rendered triangulation error / distance (measured ≤ 0.013)
QUANT_PX = 0.25  # rendered centroid vs exact silhouette centre (measured ≤ 0.2 px)

# --------------------------------------------------------------------------- helpers


def _disc_image(centre: tuple[float, float], radius: float, colour=(220, 20, 30),
                image: np.ndarray | None = None) -> np.ndarray:
    """640×480 image with a hard-edged disc: pixels whose centre is within ``radius``."""
    img = np.empty((480, 640, 3), np.uint8) if image is None else image
    if image is None:
        img[...] = BACKGROUND
    rows, cols = np.mgrid[0:480, 0:640]
    inside = (cols + 0.5 - centre[0]) ** 2 + (rows + 0.5 - centre[1]) ** 2 <= radius**2
    img[inside] = colour
    return img


def _hsv_rgb(h_deg: float, s: float, v: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(h_deg / 360.0, s, v)
    return round(r * 255), round(g * 255), round(b * 255)


def _silhouette_centre(cam: PinholeCamera, R: np.ndarray, p: np.ndarray, centre: np.ndarray,
                       radius: float) -> np.ndarray:
    """Centre [px] of the ellipse a sphere projects to: the tangent cone (half-angle α) around
    the ray at angle θ to the optical axis meets the image plane between tan(θ ± α), so the
    centre is at ½(tan(θ+α) + tan(θ−α)) along the radial direction — outward of tan θ."""
    x = R.T @ (centre - p)
    dist = float(np.linalg.norm(x))
    alpha = math.asin(radius / dist)
    theta = math.acos(x[2] / dist)
    rho = 0.5 * (math.tan(theta + alpha) + math.tan(theta - alpha))
    radial = x[:2] / max(float(np.linalg.norm(x[:2])), 1e-15)
    return np.array([cam.cx + cam.fx * rho * radial[0], cam.cy + cam.fy * rho * radial[1]])


@pytest.fixture(scope="module")
def mj():
    """The foveated head in MuJoCo (nominal model) with a rendered and a projected pipeline."""
    cfg = load_config(DEFAULT, ["sim.kind=mujoco"])
    system = build(cfg)
    rendered = Perception.from_config(cfg.perception.model_copy(update={"mode": "rendered"}),
                                      system.model)
    projected = Perception.from_config(
        cfg.perception.model_copy(update={"mode": "projected", "pixel_noise_px": 0.0}),
        system.model)
    yield cfg, system, rendered, projected
    system.sim.close()


def _observe_both(system, rendered, projected, q, r):
    system.sim.reset(q[: system.model.n_joints])
    system.sim.set_target(r)
    rendered.reset()
    projected.reset()
    return (rendered.observe(0.0, q, system.sim, r), projected.observe(0.0, q, system.sim, r))


# --------------------------------------------------------------------------- segmentation


@pytest.mark.parametrize("seed", range(6))
def test_segment_disc_centroid_subpixel(seed):
    """A disc of radius 80 px at a random sub-pixel centre: centroid within 0.05 px (the lattice
    error of an 80 px binary disc is ≤ 0.04 px; it grows to ≈ 0.13 px at 10 px)."""
    rng = np.random.default_rng(seed)
    centre = (float(rng.uniform(150, 490)), float(rng.uniform(120, 360)))
    blob = segment(_disc_image(centre, 80.0), RED_LOW, RED_HIGH, 3)
    assert blob is not None
    np.testing.assert_allclose(blob.uv, centre, atol=0.05)
    assert abs(blob.pixel_count - math.pi * 80.0**2) < 2 * math.pi * 80.0  # ≈ area


def test_segment_uses_continuous_pixel_coordinates():
    """One pixel (i, j) = (10, 20) → centroid (10.5, 20.5), not (10, 20)."""
    img = np.full((480, 640, 3), BACKGROUND, np.uint8)
    img[20, 10] = (255, 0, 0)
    blob = segment(img, RED_LOW, RED_HIGH, 1)
    assert blob is not None
    np.testing.assert_array_equal(blob.uv, [10.5, 20.5])
    assert blob.pixel_count == 1 and blob.bbox == (10, 20, 10, 20)


def test_hsv_mask_matches_colorsys():
    """The vectorised H, S, V test equals colorsys pixel by pixel (random colours, wrapping and
    non-wrapping hue ranges)."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    for low, high in ((RED_LOW, RED_HIGH), ((100.0, 0.2, 0.1), (260.0, 0.9, 0.95))):
        expected = np.zeros(img.shape[:2], bool)
        for (i, j), _ in np.ndenumerate(expected):
            h, s, v = colorsys.rgb_to_hsv(*(img[i, j] / 255.0))
            h *= 360.0
            in_h = (h >= low[0] or h <= high[0]) if low[0] > high[0] else low[0] <= h <= high[0]
            expected[i, j] = in_h and low[1] <= s <= high[1] and low[2] <= v <= high[2]
        got = hsv_mask(img, low, high)
        # float32 vs float64 may flip pixels lying exactly on a bound; there should be ~none
        assert np.sum(got != expected) <= 2, (low, high)
        assert expected.any()


def test_hue_wraps_around_zero():
    """[340°, 20°] takes 350° and 10° but not 30° or 330°; [100°, 140°] takes only green."""
    img = np.full((480, 640, 3), BACKGROUND, np.uint8)
    for k, hue in enumerate((350.0, 10.0, 30.0, 330.0, 120.0)):
        _disc_image((60.0 + 120 * k, 240.0), 20.0, _hsv_rgb(hue, 0.9, 0.9), img)
    mask = hsv_mask(img, RED_LOW, RED_HIGH)
    seen = [bool(mask[240, 60 + 120 * k]) for k in range(5)]
    assert seen == [True, True, False, False, False]
    green = hsv_mask(img, (100.0, 0.5, 0.2), (140.0, 1.0, 1.0))
    assert [bool(green[240, 60 + 120 * k]) for k in range(5)] == [False] * 4 + [True]
    assert segment(img, RED_LOW, RED_HIGH, 3) is not None


def test_segment_min_blob_and_nothing():
    img = np.full((480, 640, 3), BACKGROUND, np.uint8)
    assert segment(img, RED_LOW, RED_HIGH, 1) is None
    img[100:103, 200:204] = (250, 10, 10)  # 12 px
    assert segment(img, RED_LOW, RED_HIGH, 13) is None
    blob = segment(img, RED_LOW, RED_HIGH, 12)
    assert blob is not None and blob.pixel_count == 12
    np.testing.assert_allclose(blob.uv, [202.0, 101.5])


def test_segment_takes_the_largest_blob():
    """A small blob first in raster order, a larger one below: the larger wins."""
    img = _disc_image((100.0, 50.0), 8.0)
    _disc_image((400.25, 300.75), 15.0, image=img)
    _disc_image((600.0, 450.0), 5.0, image=img)
    blob = segment(img, RED_LOW, RED_HIGH, 3)
    assert blob is not None
    np.testing.assert_allclose(blob.uv, [400.25, 300.75], atol=0.15)
    assert blob.pixel_count > math.pi * 14.0**2


def test_segment_accepts_float_images():
    img = _disc_image((320.3, 240.6), 30.0).astype(np.float64) / 255.0
    a = segment(img, RED_LOW, RED_HIGH, 3)
    b = segment((img * 255).round().astype(np.uint8), RED_LOW, RED_HIGH, 3)
    assert a is not None and b is not None
    np.testing.assert_allclose(a.uv, b.uv)


# --------------------------------------------------------------------------- triangulation


def _random_stereo(seed: int):
    """The foveated head's wide pair at a random pose, and a point in front of both cameras."""
    model = build_model(load_config(DEFAULT))
    rng = np.random.default_rng(seed)
    q = model.random_configuration(rng, margin=0.2)
    model.update(q)
    names = [e.wide for e in model.eyes]
    poses = tuple(model.camera_pose(n) for n in names)
    cams = tuple(model.cameras[n] for n in names)
    axis = sum(R[:, 2] for R, _ in poses)
    mid = sum(p for _, p in poses) / 2
    point = mid + rng.uniform(0.3, 4.0) * axis / np.linalg.norm(axis) + rng.normal(0, 0.03, 3)
    return cams, poses, point, rng


@pytest.mark.parametrize("seed", range(8))
def test_triangulation_of_exact_projections(seed):
    cams, poses, point, _ = _random_stereo(seed)
    uv = [project(c, R, p, point) for c, (R, p) in zip(cams, poses, strict=True)]
    assert all(np.all(np.isfinite(x)) for x in uv)
    res = triangulate(cams, poses, uv[0], uv[1])
    assert res is not None
    assert np.linalg.norm(res.point - point) < 1e-9
    assert res.residual_m < 1e-9
    assert res.confident  # 0.3–4 m with a 90 mm baseline


def test_triangulation_noisy_rays_have_residual():
    cams, poses, point, rng = _random_stereo(3)
    uv1 = project(cams[0], *poses[0], point) + rng.normal(0, 0.5, 2)
    uv2 = project(cams[1], *poses[1], point) + rng.normal(0, 0.5, 2)
    res = triangulate(cams, poses, uv1, uv2)
    assert res is not None
    assert res.residual_m > 1e-6
    assert np.linalg.norm(res.point - point) < 0.05 * np.linalg.norm(point - poses[0][1])


def test_rays_that_do_not_meet_ahead_give_a_direction_not_a_confident_far_point():
    """Parallel and diverging rays (whose closest points lie behind the cameras) give the
    cyclopean direction 1 km away with a depth σ of kilometres, never a confident point; a
    missing pixel gives nothing."""
    from qp_gaze.perception.triangulate import FAR_M

    cam = PinholeCamera(640, 480, 400.0, 400.0, 320.0, 240.0)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along +x
    left, right = (R, np.array([0.0, 0.045, 0.0])), (R, np.array([0.0, -0.045, 0.0]))
    centre = np.array([320.0, 240.0])
    d20 = np.array([20.0, 0.0])
    up = np.array([0.0, -40.0])
    for uv1, uv2, direction in (
            (centre, centre, [1.0, 0.0, 0.0]),  # parallel
            (centre + up, centre + up, [1.0, 0.0, 0.1]),  # parallel, looking up
            (centre - d20, centre + d20, [1.0, 0.0, 0.0])):  # diverging: they meet behind
        res = triangulate((cam, cam), (left, right), uv1, uv2)
        assert res is not None and not res.confident
        assert res.inverse_depth_per_m <= 0.0
        np.testing.assert_allclose(res.point, FAR_M * np.array(direction)
                                   / np.linalg.norm(direction), atol=1e-9)
        assert res.depth_m == FAR_M and res.depth_sigma_m > 1e3
        np.testing.assert_allclose(res.direction, np.array(direction) / np.linalg.norm(direction))
    assert triangulate((cam, cam), (left, right), [np.nan, 1.0], centre) is None
    # converging: 0.09 m baseline, 40 px disparity at f = 400 → 0.9 m
    res = triangulate((cam, cam), (left, right), centre + d20, centre - d20)
    np.testing.assert_allclose(res.point, [0.9, 0.0, 0.0], atol=1e-12)
    assert res.residual_m < 1e-12 and res.confident


@pytest.mark.parametrize("distance_m", [0.5, 2.0, 4.0, 8.0])
def test_a_vertical_disparity_does_not_pull_the_point_near(distance_m):
    """Rays that miss each other vertically (a camera tilted in its mount, the narrow-angle
    disparity of a real head: here 1°) still cross horizontally at the target's depth. The
    closest points of the two 3-D lines do not: for rays converging by γ and skewed by ε, they
    lie at B·γ/(γ² + ε²) — 1.1 m for a target 4 m away (γ = 1.3°) — and a head that aimed there
    crossed its eyes onto ever nearer points (339 px off, a head of the model-error study).
    The point is where the rays cross in the plane of the baseline and the viewing direction;
    its depth is 1/ŵ, the residual the vertical gap there."""
    f, base = 381.0, 0.09
    cam = PinholeCamera(640, 480, f, f, 320.0, 240.0)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along +x
    tilt = np.deg2rad(1.0)  # the right camera tilted down by 1° in its mount
    c, s_ = np.cos(tilt), np.sin(tilt)
    R_tilted = R @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
    left, right = (R, np.array([0.0, base / 2, 0.0])), (R, np.array([0.0, -base / 2, 0.0]))
    target = np.array([distance_m, 0.0, 0.0])
    uv1 = project(cam, *left, target)
    uv2 = project(cam, R_tilted, right[1], target)  # what the tilted camera sees …
    res = triangulate((cam, cam), (left, right), uv1, uv2)  # … through the nominal model
    assert res is not None and res.confident
    assert res.point[0] == pytest.approx(distance_m, rel=1e-3), res.point
    assert res.depth_m == pytest.approx(1.0 / res.inverse_depth_per_m, rel=0.01)  # γ ≈ tan γ
    gap = distance_m * np.tan(tilt)  # the rays' vertical distance at the target
    assert res.residual_m == pytest.approx(gap, rel=0.01)
    assert abs(res.point[1]) < 1e-9  # symmetric across: the target's azimuth


@pytest.mark.parametrize("distance_m", [0.5, 4.0, 12.0])
def test_depth_sigma_is_the_stereo_law_and_matches_the_scatter(distance_m):
    """Straight ahead of a parallel pair (f = 381 px, B = 90 mm): σ_Z = √2·Z²·σ_px/(f·B) —
    0.16 m at 4 m — along the viewing ray, σ_⊥ = Z·σ_px/(√2·f) across it. At a random head
    pose (the target off-centre in both images), 4000 noisy triangulations scatter as the
    stated covariance says (within 10 %): the filter's R grows with depth² where it should."""
    f, base, sigma = 381.3611496301472, 0.09, 0.25
    cam = PinholeCamera(640, 480, f, f, 320.0, 240.0)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along +x
    rig = ((R, np.array([0.0, base / 2, 0.0])), (R, np.array([0.0, -base / 2, 0.0])))
    ahead = np.array([distance_m, 0.0, 0.0])
    uv = [project(cam, Rc, pc, ahead) for Rc, pc in rig]
    res = triangulate((cam, cam), rig, uv[0], uv[1], pixel_sigma_px=sigma)
    assert res.depth_sigma_m == pytest.approx(math.sqrt(2) * distance_m**2 * sigma / (f * base),
                                              rel=0.02)
    evals, evecs = np.linalg.eigh(res.covariance)
    np.testing.assert_allclose(abs(evecs[:, -1] @ [1.0, 0.0, 0.0]), 1.0, atol=1e-9)
    assert evals[-1] == pytest.approx(res.depth_sigma_m**2, rel=1e-9)
    np.testing.assert_allclose(np.sqrt(evals[:2]), distance_m * sigma / (math.sqrt(2) * f),
                               rtol=0.02)

    cams, poses, _, _ = _random_stereo(2)
    mid = 0.5 * (poses[0][1] + poses[1][1])
    axis = sum(Rc[:, 2] for Rc, _ in poses)
    point = mid + distance_m * axis / np.linalg.norm(axis)
    exact = [project(c, Rc, pc, point) for c, (Rc, pc) in zip(cams, poses, strict=True)]
    res = triangulate(cams, poses, exact[0], exact[1], pixel_sigma_px=sigma)
    rng = np.random.default_rng(4)
    pts = [triangulate(cams, poses, exact[0] + rng.normal(0, sigma, 2),
                       exact[1] + rng.normal(0, sigma, 2)).point for _ in range(4000)]
    d = np.asarray(pts) - point
    evals, evecs = np.linalg.eigh(res.covariance)
    scatter = np.std(d @ evecs, axis=0)  # along the stated principal axes
    np.testing.assert_allclose(scatter, np.sqrt(evals), rtol=0.1)
    assert np.sqrt(evals[-1]) == pytest.approx(res.depth_sigma_m, rel=1e-9)


def test_depth_is_confident_only_while_its_interval_excludes_infinity():
    """ŵ − 3σ_ŵ > 0: at σ_px = 0.25 px the wide pair is confident to ≈ 32 m, not at 60 m."""
    cams, poses, _, _ = _random_stereo(5)
    mid = 0.5 * (poses[0][1] + poses[1][1])
    axis = sum(R[:, 2] for R, _ in poses)
    for d, confident in ((4.0, True), (25.0, True), (60.0, False), (500.0, False)):
        point = mid + d * axis / np.linalg.norm(axis)
        uv = [project(c, R, p, point, inside_only=False)
              for c, (R, p) in zip(cams, poses, strict=True)]
        res = triangulate(cams, poses, uv[0], uv[1], pixel_sigma_px=0.25)
        assert res.confident is confident, d
        assert res.inverse_depth_per_m == pytest.approx(1.0 / d, rel=0.02)
        np.testing.assert_allclose(res.point, point, rtol=1e-6)  # exact rays still meet


# --------------------------------------------------------------------------- filter


def test_filter_converges_on_constant_velocity_and_extrapolates():
    """60 Hz, σ = 2 mm noise, σ_a = 0.1 m/s²: after 3 s ṙ is within 5 % (measured ≤ 2.2 %), and
    r extrapolated 0.5 s past the last measurement within 1.5 cm (measured 2.3 mm)."""
    v = np.array([0.4, -0.25, 0.15])
    r0 = np.array([1.0, 0.1, 1.5])
    rng = np.random.default_rng(0)
    f = TargetFilter(accel_sigma_m_s2=0.1, meas_sigma_m=0.002)
    for k in range(300):
        t = k / 60.0
        f.update(t, r0 + v * t + rng.normal(0, 0.002, 3))
        if k >= 180:
            assert np.linalg.norm(f.estimate(t)[1] - v) < 0.05 * np.linalg.norm(v), t
    t_last = 299 / 60.0
    r, rdot = f.estimate(t_last + 0.5)
    assert np.linalg.norm(r - (r0 + v * (t_last + 0.5))) < 0.015
    np.testing.assert_array_equal(rdot, f.x[3:])


def test_filter_first_measurement_and_noise_free_tracking():
    """First update: r = z, ṙ = 0; with the default tuning and exact data ṙ is exact."""
    f = TargetFilter(accel_sigma_m_s2=20.0, meas_sigma_m=0.002)
    assert not f.initialised
    with pytest.raises(RuntimeError):
        f.estimate(0.0)
    f.update(1.0, [1.0, 2.0, 3.0])
    r, v = f.estimate(1.5)
    np.testing.assert_array_equal(r, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(v, 0.0)
    vel = np.array([0.3, 0.0, -0.2])
    for k in range(1, 60):
        f.update(1.0 + k / 60, np.array([1.0, 2.0, 3.0]) + vel * k / 60)
    np.testing.assert_allclose(f.estimate(f.t)[1], vel, atol=1e-6)
    with pytest.raises(ValueError):
        f.predict(0.5)  # backwards in time
    f.reset()
    assert not f.initialised


def _reference_kalman(sigma_a: float, sigma_m: float, sigma_v0: float, times, zs, covs=None):
    """The filter of the module docstring in 6 × 6 matrices (the textbook form)."""
    I3, H = np.eye(3), np.hstack([np.eye(3), np.zeros((3, 3))])
    x, P, t0 = None, None, None
    out = []
    for k, (t, z) in enumerate(zip(times, zs, strict=True)):
        Rm = sigma_m**2 * I3 + (covs[k] if covs is not None else 0.0)
        if x is None:
            x = np.concatenate([z, np.zeros(3)])
            P = np.zeros((6, 6))
            P[:3, :3], P[3:, 3:] = Rm, sigma_v0**2 * I3
        else:
            tau, q = t - t0, sigma_a**2
            F = np.eye(6)
            F[:3, 3:] = tau * I3
            Q = np.block([[q * tau**4 / 4 * I3, q * tau**3 / 2 * I3],
                          [q * tau**3 / 2 * I3, q * tau**2 * I3]])
            x, P = F @ x, F @ P @ F.T + Q
            K = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rm)
            x = x + K @ (z - H @ x)
            A = np.eye(6) - K @ H
            P = A @ P @ A.T + K @ Rm @ K.T
        t0 = t
        out.append((x.copy(), P.copy()))
    return out


def test_filter_equals_the_6x6_kalman_filter():
    """The scalar 2 × 2 covariance (P = P₂ ⊗ I₃) gives the 6 × 6 filter's state and covariance
    on irregular frames of a noisy moving target."""
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.005, 0.05, 200))
    zs = [np.array([1.0, 0.1, 1.6]) + 0.3 * np.sin(t) + rng.normal(0, 0.002, 3) for t in times]
    f = TargetFilter(accel_sigma_m_s2=2.0, meas_sigma_m=0.002, init_velocity_sigma_m_s=10.0)
    ref = _reference_kalman(2.0, 0.002, 10.0, times, zs)
    for t, z, (x, P) in zip(times, zs, ref, strict=True):
        f.update(t, z)
        np.testing.assert_allclose(f.x, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.covariance, P, rtol=1e-9, atol=1e-18)


def test_filter_with_anisotropic_noise_equals_the_6x6_kalman_filter():
    """Per-frame stereo covariances (depth σ 1 mm … 0.5 m along changing directions, as from
    the triangulation): state and covariance as the textbook filter's."""
    rng = np.random.default_rng(6)
    times = np.cumsum(rng.uniform(0.005, 0.05, 150))
    zs, covs = [], []
    for t in times:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        depth_sigma, lateral = rng.uniform(1e-3, 0.5), rng.uniform(1e-4, 5e-3)
        covs.append(depth_sigma**2 * np.outer(u, u) + lateral**2 * (np.eye(3) - np.outer(u, u)))
        zs.append(np.array([2.0, 0.3, 1.6]) + 0.5 * np.sin(t) + rng.normal(0, 0.01, 3))
    f = TargetFilter(accel_sigma_m_s2=2.0, meas_sigma_m=0.002, init_velocity_sigma_m_s=10.0)
    ref = _reference_kalman(2.0, 0.002, 10.0, times, zs, covs)
    for t, z, c, (x, P) in zip(times, zs, covs, ref, strict=True):
        f.update(t, z, c)
        np.testing.assert_allclose(f.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(f.covariance, P, rtol=1e-8, atol=1e-16)


def test_project_inside_equals_camera_project():
    from qp_gaze.perception.pipeline import project_inside

    rng = np.random.default_rng(9)
    for seed in range(6):
        cams, poses, point, _ = _random_stereo(seed)
        for cam, (R, p) in zip(cams, poses, strict=True):
            for x in [point, *(point + rng.normal(0, 1.5, (40, 3))), p, [np.nan, 0.0, 1.0]]:
                want = project(cam, R, p, np.asarray(x, float), inside_only=True)
                got = project_inside(cam, R, p, list(np.asarray(x, float)))
                if np.all(np.isfinite(want)):
                    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
                else:
                    assert got is None


# --------------------------------------------------------------------------- pipeline (MuJoCo)


def test_rendered_triangulation_per_distance(mj):
    """Rendered vs truth ≤ 2.5 % of d; rendered pixels = exact silhouette centres ± 0.25 px;
    rendered vs projected (noise 0) ≤ bias + 0.25 px and ≤ 2.5 % of d; projected = truth."""
    _, system, rendered, projected = mj
    m = system.model
    lines = []
    worst_sil = 0.0
    for d in DISTANCES:
        for label, direction in DIRECTIONS.items():
            u = np.array(direction) / np.linalg.norm(direction)
            r = WIDE_MID + d * u
            o_r, o_p = _observe_both(system, rendered, projected, system.q0, r)
            assert o_r.status == "seen" and o_p.status == "seen", (d, label)
            err = float(np.linalg.norm(o_r.r_measured - r))
            assert err <= REL_ERROR_BOUND * d, (d, label, err)
            assert np.linalg.norm(o_p.r_measured - r) < 1e-8
            assert np.linalg.norm(o_r.r_measured - o_p.r_measured) <= REL_ERROR_BOUND * d
            for i, cam_name in enumerate(rendered.cameras):
                R, p = system.sim.camera_pose(cam_name)
                sil = _silhouette_centre(m.cameras[cam_name], R, p, r, TARGET_RADIUS_M)
                worst_sil = max(worst_sil, float(np.abs(o_r.uv[i] - sil).max()))
                assert np.abs(o_r.uv[i] - sil).max() <= QUANT_PX, (d, label, cam_name)
                bias = np.abs(sil - o_p.uv[i]).max()
                assert np.abs(o_r.uv[i] - o_p.uv[i]).max() <= bias + QUANT_PX
            # the filter's first estimate is the measurement itself
            np.testing.assert_allclose(o_r.r, o_r.r_measured)
            lines.append(f"d={d:3.1f} {label:10s} err={err * 1e3:7.2f} mm "
                         f"({100 * err / d:5.2f} %) res={o_r.triangulation_residual_m * 1e3:.3f}"
                         f" mm |Δuv|={np.abs(o_r.uv - o_p.uv).max():.3f} px "
                         f"blobs={o_r.pixel_count}")
    print("\n" + "\n".join(lines) + f"\nrendered vs silhouette centre ≤ {worst_sil:.3f} px")


@pytest.mark.parametrize("seed", range(4))
def test_rendered_triangulation_at_random_head_poses(mj, seed):
    """Random head poses (20 % inside the limits), target 1 m along the mean wide-camera axis:
    rendered ≤ 2.5 % of d from the truth, projected exact."""
    _, system, rendered, projected = mj
    m = system.model
    rng = np.random.default_rng(100 + seed)
    q = m.random_configuration(rng, margin=0.2)
    q[m.n_joints:] = m.rest[m.n_joints:]
    system.sim.reset(q[: m.n_joints])
    poses = [system.sim.camera_pose(c) for c in rendered.cameras]
    axis = sum(R[:, 2] for R, _ in poses)
    mid = sum(p for _, p in poses) / 2
    d = 1.0
    r = mid + d * axis / np.linalg.norm(axis)
    o_r, o_p = _observe_both(system, rendered, projected, q, r)
    assert o_r.status == "seen" and o_p.status == "seen"
    assert np.linalg.norm(o_r.r_measured - r) <= REL_ERROR_BOUND * d
    assert np.linalg.norm(o_p.r_measured - r) < 1e-8


def test_projected_noise_is_seeded_and_gives_residual(mj):
    cfg, system, _, _ = mj
    pcfg = cfg.perception.model_copy(update={"mode": "projected", "pixel_noise_px": 0.5})
    r = WIDE_MID + np.array([1.0, 0.1, -0.05])
    system.sim.reset(system.q0[: system.model.n_joints])
    system.sim.set_target(r)
    a = Perception.from_config(pcfg, system.model, seed=7).observe(0.0, system.q0, system.sim, r)
    b = Perception.from_config(pcfg, system.model, seed=7).observe(0.0, system.q0, system.sim, r)
    c = Perception.from_config(pcfg, system.model, seed=8).observe(0.0, system.q0, system.sim, r)
    np.testing.assert_array_equal(a.r_measured, b.r_measured)
    assert not np.array_equal(a.r_measured, c.r_measured)
    assert a.triangulation_residual_m > 0
    assert np.linalg.norm(a.r_measured - r) < 0.05  # 0.5 px of a 34 px disparity ≈ 1.5 %


@pytest.mark.parametrize("mode", ["projected", "rendered"])
def test_target_loss_held_predicted_lost_and_reseen(mj, mode):
    """Seen while moving at 0.2 m/s → put behind the head: held (ṙ = 0) for hold_s, predicted
    with the last velocity until hold_s + predict_s, then lost (rest point); seen again during
    "held" keeps the filter, seen again after "lost" resets it (ṙ = 0)."""
    cfg, system, rendered, projected = mj
    per = rendered if mode == "rendered" else projected
    hold, pred = cfg.perception.hold_s, cfg.perception.predict_s
    rate = 60.0 if mode == "projected" else 20.0  # fewer renders
    sim, q = system.sim, system.q0
    sim.reset(q[: system.model.n_joints])
    per.reset()
    v = np.array([0.0, 0.2, 0.0])
    behind = np.array([-1.0, 0.0, 1.6])

    def at(t: float, r: np.ndarray):
        sim.set_target(r)
        return per.observe(t, q, sim, r)

    def moving(t: float) -> np.ndarray:
        return WIDE_MID + np.array([1.0, -0.1, 0.0]) + v * t

    est = per.estimate(0.0)
    assert est.status == "lost" and np.all(np.isfinite(est.r))
    np.testing.assert_allclose(est.r, per.rest_point)
    k = 0
    while k / rate < 0.6:
        assert at(k / rate, moving(k / rate)).status == "seen"
        k += 1
    t_miss = k / rate
    first = at(t_miss, behind)
    assert first.status == "held"
    assert np.isnan(first.uv).all()  # out of both views
    r_hold = first.r.copy()
    v_hold = per.filter.estimate(t_miss)[1]  # the velocity "predicted" will extrapolate with
    assert np.linalg.norm(r_hold - moving(t_miss)) < 0.02
    np.testing.assert_array_equal(first.rdot, 0.0)
    while (k + 1) / rate < t_miss + hold + pred + 0.2:
        k += 1
        t = k / rate
        tau = t - t_miss
        if min(abs(tau - hold), abs(tau - hold - pred)) < 1e-6:
            continue  # exactly on a boundary
        obs = at(t, behind)
        want = "held" if tau < hold else "predicted" if tau < hold + pred else "lost"
        assert obs.status == want, (t, tau, obs.status)
        assert np.all(np.isfinite(obs.r)) and np.all(np.isfinite(obs.rdot))
    # control-rate read-outs between frames
    e = per.estimate(t_miss + 0.5 * hold)
    assert e.status == "held"
    np.testing.assert_array_equal(e.r, r_hold)
    e = per.estimate(t_miss + hold + 0.5 * pred)
    assert e.status == "predicted"
    np.testing.assert_array_equal(e.rdot, v_hold)
    if mode == "projected":  # exact pixels; rendered ones carry mm-level depth jitter
        assert np.linalg.norm(e.rdot - v) < 1e-6
    np.testing.assert_allclose(e.r, r_hold + 0.5 * pred * e.rdot, atol=1e-12)
    e = per.estimate(t_miss + hold + pred + 0.01)
    assert e.status == "lost"
    np.testing.assert_array_equal(e.r, per.rest_point)
    np.testing.assert_array_equal(e.rdot, 0.0)
    # seen again after "lost": the filter starts afresh
    k += 1
    t_back = k / rate

    def again(t: float) -> np.ndarray:
        return moving(t - t_back)

    obs = at(t_back, again(t_back))
    assert obs.status == "seen"
    np.testing.assert_array_equal(obs.rdot, 0.0)
    np.testing.assert_allclose(obs.r, obs.r_measured)
    # lost briefly and seen again while "held": the filter keeps its velocity
    for _ in range(3):
        k += 1
        assert at(k / rate, again(k / rate)).status == "seen"
    k += 1
    assert at(k / rate, behind).status == "held"
    k += 1
    obs = at(k / rate, again(k / rate))
    assert obs.status == "seen"
    assert np.linalg.norm(obs.rdot) > 0.05  # a reset filter would give ṙ = 0
    if mode == "projected":
        assert np.linalg.norm(obs.rdot - v) < 1e-3


class _YawedSim:
    """The model's own camera poses, but camera ``name`` yawed by ``yaw_rad`` about its y axis
    (its image's vertical): an eye-pan zero error the model does not know."""

    def __init__(self, model, q, name=None, yaw_rad=0.0):
        self.model, self.q, self.name, self.yaw = model, q, name, yaw_rad

    def camera_pose(self, name):
        self.model.update(self.q)
        R, p = self.model.camera_pose(name)
        if name == self.name:
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            R = R @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return R, p


def test_rays_that_stop_meeting_restart_the_filter_on_a_direction():
    """Tracked at 2 m, then the target at 4 m while the right wide camera looks 1.7° outward
    unknown to the model (its rays now diverge): the first such frame restarts the filter — a
    position update would have kept the confident 2 m depth — on the cyclopean direction 1 km
    away, never confident; later frames replace that direction rather than fuse it (fusing rays
    from a moving head would triangulate them by its motion); the true target lies within the
    rays' divergence of that direction."""
    from qp_gaze.perception.triangulate import FAR_M

    model = build_model(load_config(DEFAULT))
    cfg = load_config(DEFAULT, ["perception.mode=projected"]).perception
    per = Perception.from_config(cfg, model)
    q = model.rest.copy()
    near = WIDE_MID + np.array([2.0, 0.0, 0.0])
    for k in range(30):
        obs = per.observe(k / 60.0, q, _YawedSim(model, q), near)
        assert obs.status == "seen" and obs.depth_confident
    np.testing.assert_allclose(obs.r, near, atol=1e-9)
    far = WIDE_MID + np.array([4.0, 0.0, 0.0])
    sim = _YawedSim(model, q, "right_wide", -math.radians(1.7))  # -: towards the right
    directions = []
    for k in range(30, 40):
        q = q + 0.002 * np.sin(k) * np.eye(model.nq)[model.index("neck_yaw")]  # the head moves
        sim.q = q
        obs = per.observe(k / 60.0, q, sim, far)
        assert obs.status == "seen" and not obs.depth_confident
        assert obs.depth_sigma_m > 1e3
        d = obs.r - WIDE_MID
        assert np.linalg.norm(d) == pytest.approx(FAR_M, rel=1e-3)
        np.testing.assert_allclose(obs.r, obs.r_measured, atol=1e-9)  # not fused: the latest
        np.testing.assert_array_equal(obs.rdot, 0.0)
        directions.append(d / np.linalg.norm(d))
        angle = math.acos(min(1.0, float(directions[-1] @ (far - WIDE_MID)) / 4.0))
        assert angle < math.radians(1.7) / 2 + 1e-3
    # back to a camera the model knows: the rays meet again, the filter restarts confidently
    obs = per.observe(40 / 60.0, q, _YawedSim(model, q), far)
    assert obs.depth_confident
    np.testing.assert_allclose(obs.r, far, atol=1e-6)


def test_truth_mode_passes_the_scenario_through(mj):
    cfg, system, _, _ = mj
    per = Perception.from_config(cfg.perception.model_copy(update={"mode": "truth"}),
                                 system.model)
    assert per.estimate(0.0).status == "lost"
    r, v = np.array([1.0, 0.2, 1.5]), np.array([0.1, 0.0, -0.2])
    obs = per.observe(0.3, None, None, r, v)
    assert obs.status == "truth"
    np.testing.assert_array_equal(obs.r, r)
    np.testing.assert_array_equal(obs.rdot, v)
    e = per.estimate(0.31)
    assert e.status == "truth"
    np.testing.assert_allclose(e.r, r + 0.01 * v)


def test_rest_point_is_the_rest_tip_and_model_is_restored():
    model = build_model(load_config(DEFAULT))
    q = model.rest.copy()
    q[0] = 0.3
    model.update(q)
    per = Perception.from_config(load_config(DEFAULT).perception, model)
    np.testing.assert_allclose(per.rest_point, [1.095, 0.0, 1.62], atol=1e-12)
    np.testing.assert_array_equal(model.q, q)


def test_robot_without_wide_cameras_allows_only_truth():
    cfg = load_config(ROOT / "tasks" / "pan_tilt.yaml")
    model = build_model(cfg)
    for mode in ("projected", "rendered"):
        with pytest.raises(ConfigError) as info:
            Perception.from_config(cfg.perception.model_copy(update={"mode": mode}), model)
        err = info.value
        assert err.file == "perception" and err.key == "perception.mode"
        assert "wide stereo pair" in err.message and "truth" in err.message
    per = Perception.from_config(cfg.perception.model_copy(update={"mode": "truth"}), model)
    assert per.cameras == ()
    assert per.observe(0.0, None, None, np.array([1.0, 0.0, 1.0])).status == "truth"


def test_rendered_mode_needs_a_rendering_sim():
    cfg = load_config(DEFAULT)
    system = build(cfg)  # kinematic sim: no cameras
    per = Perception.from_config(cfg.perception.model_copy(update={"mode": "rendered"}),
                                 system.model)
    with pytest.raises(ConfigError):
        per.observe(0.0, system.q0, system.sim, np.array([1.0, 0.0, 1.6]))
    # projected mode falls back to the controller's poses (the kinematic sim is the model)
    per = Perception.from_config(cfg.perception.model_copy(update={"mode": "projected"}),
                                 system.model)
    r = WIDE_MID + np.array([1.0, 0.05, 0.0])
    obs = per.observe(0.0, system.q0[: system.model.n_joints], system.sim, r)
    assert obs.status == "seen"
    assert np.linalg.norm(obs.r_measured - r) < 1e-8


def test_triangulation_uses_the_controllers_poses(mj):
    """The sim's head at q0, the controller believing neck_yaw is 0.02 rad further: projected
    pixels come from the (true) sim cameras, the triangulation from the model's, so the point
    moves rigidly with the believed camera motion, r' = R_m R_sᵀ (r − p_s) + p_m."""
    _, system, _, projected = mj
    m, sim = system.model, system.sim
    r = WIDE_MID + np.array([1.0, 0.1, -0.05])
    sim.reset(system.q0[: m.n_joints])
    sim.set_target(r)
    projected.reset()
    q_believed = system.q0.copy()
    q_believed[m.index("neck_yaw")] += 0.02
    obs = projected.observe(0.0, q_believed, sim, r)
    R_s, p_s = sim.camera_pose("left_wide")
    m.update(q_believed)
    R_m, p_m = m.camera_pose("left_wide")
    np.testing.assert_allclose(obs.r_measured, R_m @ R_s.T @ (r - p_s) + p_m, atol=1e-8)
    assert np.linalg.norm(obs.r_measured - r) > 0.015  # ≈ 0.02 rad × 1 m


def test_black_is_not_red_even_with_a_zero_value_bound():
    from qp_gaze.perception import hsv_mask

    black = np.zeros((4, 4, 3), np.uint8)
    assert not hsv_mask(black, (340, 0.5, 0.0), (20, 1, 1)).any()
