"""Two-view triangulation: the midpoint of the common perpendicular of the two viewing rays.

Camera i at pose (R_i, p_i) (world ← optical frame) sees the target at pixel (u_i, v_i); its
viewing ray is x_i(s) = p_i + s·d_i with the unit direction

    d_i = R_i · n(((u_i − cx)/fx, (v_i − cy)/fy, 1)),      n(a) = a / ‖a‖,

so s_i is the distance [m] from the optical centre along the ray. With w = p_1 − p_2,
b = d_1·d_2, d = d_1·w, e = d_2·w, the closest points of the two (infinite) lines are at

    s_1 = (b·e − d) / (1 − b²),      s_2 = (e − b·d) / (1 − b²),

the estimate is their midpoint ½(x_1(s_1) + x_2(s_2)) and the residual is the ray-to-ray
distance ‖x_1(s_1) − x_2(s_2)‖ [m] (0 for exact projections of one point).

Chosen over the linear DLT because its residual is a distance in metres, it needs no projection
matrices and it degrades gracefully; the two agree for exact data. Rejected (None): rays
closer to parallel than ``min_angle_rad`` (1 − b² < sin² of it; the depth is then ill-posed —
1e-3 rad is ≈ 90 m for a 9 cm baseline) and closest points at or behind an optical centre
(s_i ≤ ``min_range_m``).
"""

from __future__ import annotations

import math

import numpy as np

from qp_gaze.camera import PinholeCamera

Pose = tuple[np.ndarray, np.ndarray]


def viewing_ray(camera: PinholeCamera, pose: Pose, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin [m], unit direction) in the world of the ray through pixel ``uv``."""
    R, p = pose
    return np.asarray(p, float), np.asarray(R, float) @ camera.ray_local(np.asarray(uv, float))


def _ray(camera: PinholeCamera, R: list, u: float, v: float) -> tuple[float, float, float]:
    """Unit direction (world) of the ray through pixel (u, v), in scalars (R as nested lists)."""
    a = (u - camera.cx) / camera.fx
    b = (v - camera.cy) / camera.fy
    n = math.sqrt(a * a + b * b + 1.0)
    a, b, c = a / n, b / n, 1.0 / n
    return (R[0][0] * a + R[0][1] * b + R[0][2] * c,
            R[1][0] * a + R[1][1] * b + R[1][2] * c,
            R[2][0] * a + R[2][1] * b + R[2][2] * c)


def triangulate(
    cams: tuple[PinholeCamera, PinholeCamera],
    poses: tuple[Pose, Pose],
    uv1: np.ndarray,
    uv2: np.ndarray,
    min_angle_rad: float = 1e-3,
    min_range_m: float = 1e-6,
) -> tuple[np.ndarray, float] | None:
    """World point [m] seen at ``uv1`` in ``cams[0]`` and ``uv2`` in ``cams[1]``.

    Args:
        cams: intrinsics of the two cameras.
        poses: ((R_1, p_1), (R_2, p_2)), world ← optical frame, e.g. from
            :meth:`HeadModel.camera_pose`.
        uv1, uv2: pixels (u, v) [px], continuous coordinates.
        min_angle_rad: reject rays more parallel than this.
        min_range_m: reject closest points nearer than this along either ray (behind a camera).

    Returns:
        (point_w, residual_m): the midpoint of the closest points and the ray-to-ray distance,
        or None if a pixel is not finite, the rays are near-parallel or the point is behind a
        camera.

    Computed in Python scalars (the module docstring's formulas; a handful of 3-vectors, for
    which numpy calls cost more than the arithmetic).
    """
    u1, v1 = (float(x) for x in np.asarray(uv1, float).reshape(2))
    u2, v2 = (float(x) for x in np.asarray(uv2, float).reshape(2))
    (R1, p1), (R2, p2) = poses
    return triangulate_scalars(
        cams, (np.asarray(R1, float).tolist(), np.asarray(p1, float).tolist()),
        (np.asarray(R2, float).tolist(), np.asarray(p2, float).tolist()), u1, v1, u2, v2,
        min_angle_rad, min_range_m)


def triangulate_scalars(
    cams: tuple[PinholeCamera, PinholeCamera],
    pose1: tuple[list, list],
    pose2: tuple[list, list],
    u1: float, v1: float, u2: float, v2: float,
    min_angle_rad: float = 1e-3,
    min_range_m: float = 1e-6,
) -> tuple[np.ndarray, float] | None:
    """:func:`triangulate` with the poses as nested lists (R [3][3], p [3]) and the pixels as
    floats [px]: what a caller that already holds them as Python scalars calls."""
    if not (math.isfinite(u1) and math.isfinite(v1) and math.isfinite(u2)
            and math.isfinite(v2)):
        return None
    c1, c2 = pose1[1], pose2[1]
    d1 = _ray(cams[0], pose1[0], u1, v1)
    d2 = _ray(cams[1], pose2[0], u2, v2)
    w = (c1[0] - c2[0], c1[1] - c2[1], c1[2] - c2[2])
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    d = d1[0] * w[0] + d1[1] * w[1] + d1[2] * w[2]
    e = d2[0] * w[0] + d2[1] * w[1] + d2[2] * w[2]
    den = 1.0 - b * b
    if den <= math.sin(min_angle_rad) ** 2:
        return None
    s1 = (b * e - d) / den
    s2 = (e - b * d) / den
    if s1 <= min_range_m or s2 <= min_range_m:
        return None
    x1 = [c1[i] + s1 * d1[i] for i in range(3)]
    x2 = [c2[i] + s2 * d2[i] for i in range(3)]
    mid = np.array([0.5 * (x1[i] + x2[i]) for i in range(3)])
    return mid, math.dist(x1, x2)
