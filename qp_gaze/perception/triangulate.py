"""Two-view triangulation that knows when it does not know: a point, and how well its depth is
known.

Camera i at pose (R_i, p_i) (world ← optical frame) sees the target at pixel (u_i, v_i); its
viewing ray is x_i(s) = p_i + s·d_i with the unit direction

    d_i = R_i · n(((u_i − cx)/fx, (v_i − cy)/fy, 1)),      n(a) = a / ‖a‖.

**The point.** With w = p_1 − p_2, the rays are taken where they cross in the *epipolar plane*
through both centres and the cyclopean direction ū (below; normal n = ê × ū): without their
components along n, d'_i = d_i − (d_i·n)·n, the two lines are coplanar and meet at
s_1 = (b·e − c·d)/(a·c − b²), s_2 = (a·e − b·d)/(a·c − b²) (a = d'_1·d'_1, b = d'_1·d'_2,
c = d'_2·d'_2, d = d'_1·w, e = d'_2·w). The estimate is the midpoint ½(x_1(s_1) + x_2(s_2)) of
the *rays* there and the residual their distance ‖x_1(s_1) − x_2(s_2)‖ [m] — the vertical gap
at the crossing, 0 for exact projections of one point (whose rays lie in that plane: then
these are the closest points of the two lines). Not the closest points of skew lines: for rays
converging by γ and skewed by ε out of the plane (a camera tilted by ε in its mount) those lie
at B·γ/(γ² + ε²) instead of B/γ — 1.1 m for a target 4 m away with ε = 1° —, and a head aiming
at them crossed its eyes onto ever nearer points. Chosen over the linear DLT because its
residual is a distance in metres and it needs no projection matrices; the two agree for exact
data.

**How well its depth is known.** Stereo measures depth through the vergence of the two rays. With
the cyclopean ray from the rig's centre m = ½(p_1 + p_2) along ū = n(d_1 + d_2), the baseline
across it B = ‖w⊥‖ (w⊥ = w − (w·ū)ū, ê = w⊥/B) and the signed vergence γ = (d_2 − d_1)·ê (> 0:
the rays converge ahead), the inverse depth is

    ŵ = γ / B  [1/m]     (depth Z = 1/ŵ: the symmetric triangle B/2 = Z·tan(γ/2), small γ),

linear in the disparity, so a pixel noise σ_px gives it a Gaussian error at any depth:
σ_ŵ = σ_γ/B with σ_γ² = Σᵢ var(ê·δdᵢ), each ray's first-order response to a noise σ_px on u and
v (∂d/∂(u, v) = (I − ddᵀ)·R·(e_x/fx, e_y/fy, 0)/‖a‖, a the pixel's unnormalised ray; ≈ √2·σ_px/f
for a target near both image centres). In depth that is the stereo law

    σ_Z = Z²·σ_ŵ  ≈ √2·Z²·σ_px / (f·B),      σ_⊥ = Z·√(t_1² + t_2²) / 2,  t_i = σ_px/(f_i·‖a_i‖),

σ_Z along the viewing direction u (from m to the point), σ_⊥ across it: the covariance
σ_Z²·uuᵀ + σ_⊥²·(I − uuᵀ) grows with depth² and is anisotropic (:class:`Triangulation`). The
depth is *confident* when ŵ − 3σ_ŵ > 0: the 3-σ interval of the inverse depth excludes infinity.
For the wide pair (f = 381 px, B = 90 mm) at σ_px = 0.25 px: σ_ŵ = 0.0103 /m, σ_Z = 0.16 m at
4 m, confident up to ≈ 32 m.

**Rays that do not meet ahead** — near-parallel (ŵ ≤ 1/FAR_M) or diverging (ŵ < 0: their closest
points lie behind a camera, e.g. an eye-pan zero error larger than the vergence at range) — give
no far point with a confident depth: the point is put on the cyclopean ray at FAR_M, with the
depth σ of that depth (σ_ŵ·FAR_M², 10⁴ m) — a direction, which is all the narrow cameras need
(the gaze task pulls a far target back along each eye's line of sight). Only a missing pixel
gives no triangulation at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from qp_gaze.camera import PinholeCamera

Pose = tuple[np.ndarray, np.ndarray]
FAR_M = 1.0e3  # [m] "at infinity": a 90 mm baseline verges 9e-5 rad there, 0.15 px of the narrow
CONFIDENCE_SIGMAS = 3.0  # the depth is confident when ŵ − 3σ_ŵ > 0
GATE_SIGMAS = 5.0  # a prior this many σ off the measured inverse depth is dropped
MIN_RANGE_M = 1e-6  # closest points nearer than this along a ray count as behind it
NONE, MEET, FAR = 0, 1, 2  # triangulate_rays: no pixel; the rays meet; a direction only
# out of triangulate_rays: point (3), covariance (9, row-major), residual, ŵ, σ_ŵ, depth, σ_depth,
# rig centre (3), viewing direction (3)
OUT_SIZE = 23


@dataclass(frozen=True)
class Triangulation:
    """One frame's stereo measurement (see the module docstring).

    Attributes:
        point: the estimate [m], world.
        residual_m: the rays' distance where they cross in the epipolar plane [m].
        covariance: σ_Z²·uuᵀ + σ_⊥²·(I − uuᵀ) [m²], 3 × 3.
        inverse_depth_per_m: ŵ, signed (≤ 1/FAR_M: the rays do not meet ahead).
        inverse_depth_sigma_per_m: σ_ŵ.
        depth_m: distance of the point from the rig's centre [m] (FAR_M for a direction).
        depth_sigma_m: σ_Z [m].
        confident: the depth is bounded: ŵ − 3σ_ŵ > 0.
        centre: the rig's centre m [m]; direction: unit u from m to the point.
    """

    point: np.ndarray
    residual_m: float
    covariance: np.ndarray
    inverse_depth_per_m: float
    inverse_depth_sigma_per_m: float
    depth_m: float
    depth_sigma_m: float
    confident: bool
    centre: np.ndarray
    direction: np.ndarray

    @classmethod
    def from_out(cls, kind: int, out: np.ndarray) -> Triangulation:
        """From :func:`triangulate_rays`'s result (MEET or FAR) and output vector."""
        w, sw = float(out[13]), float(out[14])
        return cls(out[0:3].copy(), float(out[12]), out[3:12].reshape(3, 3).copy(), w, sw,
                   float(out[15]), float(out[16]), is_confident(kind, w, sw),
                   out[17:20].copy(), out[20:23].copy())


def is_confident(kind: int, inverse_depth: float, sigma: float) -> bool:
    """Whether the rays met ahead and ŵ − 3σ_ŵ > 0 (the depth's interval excludes infinity)."""
    return kind == MEET and inverse_depth - CONFIDENCE_SIGMAS * sigma > 0.0


def viewing_ray(camera: PinholeCamera, pose: Pose, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin [m], unit direction) in the world of the ray through pixel ``uv``."""
    R, p = pose
    return np.asarray(p, float), np.asarray(R, float) @ camera.ray_local(np.asarray(uv, float))


@njit(cache=True)
def _ray(R: np.ndarray, r0: int, k: np.ndarray, u: float, v: float, out: np.ndarray,
         o: int) -> None:
    """out[o:o+3] ← unit world direction through pixel (u, v) of a camera with intrinsics
    k = (fx, fy, cx, cy) whose rotation is R[r0, 0:9] (row-major)."""
    a = (u - k[2]) / k[0]
    b = (v - k[3]) / k[1]
    n = math.sqrt(a * a + b * b + 1.0)
    a, b, c = a / n, b / n, 1.0 / n
    for i in range(3):
        out[o + i] = R[r0, 3 * i] * a + R[r0, 3 * i + 1] * b + R[r0, 3 * i + 2] * c


@njit(cache=True)
def _ray_variance(R: np.ndarray, r0: int, k: np.ndarray, u: float, v: float, d: np.ndarray,
                  o: int, e0: float, e1: float, e2: float, sigma_px: float) -> float:
    """Variance of ê·d for the ray d[o:o+3] through pixel (u, v) when u and v each carry a
    noise σ_px: ∂d/∂(u, v) = (I − ddᵀ)·R·(e_x/fx, e_y/fy, 0)/‖a‖, a = ((u − cx)/fx,
    (v − cy)/fy, 1)."""
    a = (u - k[2]) / k[0]
    b = (v - k[3]) / k[1]
    n = math.sqrt(a * a + b * b + 1.0)
    de = d[o] * e0 + d[o + 1] * e1 + d[o + 2] * e2
    g0, g1, g2 = e0 - de * d[o], e1 - de * d[o + 1], e2 - de * d[o + 2]  # (I − ddᵀ)ê
    gx = R[r0, 0] * g0 + R[r0, 3] * g1 + R[r0, 6] * g2  # Rᵀ(I − ddᵀ)ê, the camera's x and y
    gy = R[r0, 1] * g0 + R[r0, 4] * g1 + R[r0, 7] * g2
    sx, sy = sigma_px * gx / (k[0] * n), sigma_px * gy / (k[1] * n)
    return sx * sx + sy * sy


@njit(cache=True)
def triangulate_rays(poses: np.ndarray, r1: int, r2: int, k1: np.ndarray, k2: np.ndarray,
                     u1: float, v1: float, u2: float, v2: float, sigma_px: float,
                     out: np.ndarray) -> int:
    """Triangulate pixel (u1, v1) of camera 1 and (u2, v2) of camera 2 (the module docstring).

    poses[r1], poses[r2]: the cameras' world poses as rows [R (row-major), p] (world ← optical;
    the layout of :class:`~qp_gaze.kernels.chain.Chain`'s pose rows); k1, k2: (fx, fy, cx, cy)
    [px]; sigma_px: σ of a pixel coordinate [px]. Writes ``out`` (OUT_SIZE): point (3),
    covariance (9, row-major), residual, ŵ, σ_ŵ, depth, σ_depth, m (3), u (3). Returns NONE (a
    pixel is not finite; out untouched), MEET or FAR.
    """
    if not (math.isfinite(u1) and math.isfinite(v1) and math.isfinite(u2)
            and math.isfinite(v2)):
        return NONE
    d = np.empty(6)
    _ray(poses, r1, k1, u1, v1, d, 0)
    _ray(poses, r2, k2, u2, v2, d, 3)
    c1x, c1y, c1z = poses[r1, 9], poses[r1, 10], poses[r1, 11]
    c2x, c2y, c2z = poses[r2, 9], poses[r2, 10], poses[r2, 11]
    w0, w1, w2 = c1x - c2x, c1y - c2y, c1z - c2z
    bb = d[0] * d[3] + d[1] * d[4] + d[2] * d[5]
    dd = d[0] * w0 + d[1] * w1 + d[2] * w2
    ee = d[3] * w0 + d[4] * w1 + d[5] * w2
    den = 1.0 - bb * bb
    m0, m1, m2 = 0.5 * (c1x + c2x), 0.5 * (c1y + c2y), 0.5 * (c1z + c2z)
    # the cyclopean ray, the baseline across it and the signed vergence
    a0, a1, a2 = d[0] + d[3], d[1] + d[4], d[2] + d[5]
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if na > 1e-12:
        a0, a1, a2 = a0 / na, a1 / na, a2 / na
    else:  # opposite rays: look along the first
        a0, a1, a2 = d[0], d[1], d[2]
    along = w0 * a0 + w1 * a1 + w2 * a2
    e0, e1, e2 = w0 - along * a0, w1 - along * a1, w2 - along * a2
    base = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if base > 1e-12:
        e0, e1, e2 = e0 / base, e1 / base, e2 / base
        gamma = (d[3] - d[0]) * e0 + (d[4] - d[1]) * e1 + (d[5] - d[2]) * e2
        w_inv = gamma / base
        # δγ = ê·(δd₂ − δd₁): each ray's first-order response to its pixel's noise, along ê
        var = (_ray_variance(poses, r1, k1, u1, v1, d, 0, e0, e1, e2, sigma_px)
               + _ray_variance(poses, r2, k2, u2, v2, d, 3, e0, e1, e2, sigma_px))
        sigma_w = math.sqrt(var) / base
    else:  # coincident centres: no depth at all
        w_inv, sigma_w = -math.inf, math.inf
    # angular σ of each ray across its direction, the pixel's σ seen from the optical centre
    t1 = sigma_px / (k1[0] * math.sqrt(1.0 + ((u1 - k1[2]) / k1[0]) ** 2
                                       + ((v1 - k1[3]) / k1[1]) ** 2))
    t2 = sigma_px / (k2[0] * math.sqrt(1.0 + ((u2 - k2[2]) / k2[0]) ** 2
                                       + ((v2 - k2[3]) / k2[1]) ** 2))
    sigma_ang = math.sqrt(t1 * t1 + t2 * t2)
    kind = FAR
    if den > 1e-15 and w_inv > 1.0 / FAR_M:
        # where the rays cross in the epipolar plane (spanned by ê and ū; normal n = ê × ū):
        # the directions without their n components, d'_i = d_i − (d_i·n)·n, meet there
        n0, n1, n2 = e1 * a2 - e2 * a1, e2 * a0 - e0 * a2, e0 * a1 - e1 * a0
        h1 = d[0] * n0 + d[1] * n1 + d[2] * n2
        h2 = d[3] * n0 + d[4] * n1 + d[5] * n2
        p0, p1, p2 = d[0] - h1 * n0, d[1] - h1 * n1, d[2] - h1 * n2
        q0, q1, q2 = d[3] - h2 * n0, d[4] - h2 * n1, d[5] - h2 * n2
        aa = p0 * p0 + p1 * p1 + p2 * p2
        cc = q0 * q0 + q1 * q1 + q2 * q2
        bq = p0 * q0 + p1 * q1 + p2 * q2
        dq = p0 * w0 + p1 * w1 + p2 * w2
        eq = q0 * w0 + q1 * w1 + q2 * w2
        den_q = aa * cc - bq * bq
        s1 = (bq * eq - cc * dq) / den_q
        s2 = (aa * eq - bq * dq) / den_q
        if s1 > MIN_RANGE_M and s2 > MIN_RANGE_M:
            kind = MEET
            x1 = (c1x + s1 * d[0], c1y + s1 * d[1], c1z + s1 * d[2])
            x2 = (c2x + s2 * d[3], c2y + s2 * d[4], c2z + s2 * d[5])
            for i in range(3):
                out[i] = 0.5 * (x1[i] + x2[i])
            out[12] = math.sqrt((x1[0] - x2[0]) ** 2 + (x1[1] - x2[1]) ** 2
                                + (x1[2] - x2[2]) ** 2)
    if kind == FAR:
        out[0], out[1], out[2] = m0 + FAR_M * a0, m1 + FAR_M * a1, m2 + FAR_M * a2
        if den > 1e-15:  # distance of the (infinite) lines, as for MEET
            s1 = (bb * ee - dd) / den
            s2 = (ee - bb * dd) / den
            out[12] = math.sqrt((w0 + s1 * d[0] - s2 * d[3]) ** 2
                                + (w1 + s1 * d[1] - s2 * d[4]) ** 2
                                + (w2 + s1 * d[2] - s2 * d[5]) ** 2)
        else:  # parallel: the distance of the lines
            out[12] = base
    if kind == MEET:
        v0, v1_, v2_ = out[0] - m0, out[1] - m1, out[2] - m2
        depth = math.sqrt(v0 * v0 + v1_ * v1_ + v2_ * v2_)
        u = (v0 / depth, v1_ / depth, v2_ / depth)
    else:
        depth, u = FAR_M, (a0, a1, a2)
    sz = min(sigma_w * depth * depth, 1e12)
    sl = 0.5 * depth * sigma_ang
    for i in range(3):
        for j in range(3):
            uu = u[i] * u[j]
            out[3 + 3 * i + j] = sz * sz * uu + sl * sl * ((1.0 if i == j else 0.0) - uu)
    out[13], out[14], out[15], out[16] = w_inv, sigma_w, depth, sz
    out[17], out[18], out[19] = m0, m1, m2
    out[20], out[21], out[22] = u[0], u[1], u[2]
    return kind


@njit(cache=True)
def depth_consistent(r: np.ndarray, P: np.ndarray, out: np.ndarray) -> bool:
    """Whether a prior position r [m] with covariance P (its top-left 3 × 3 [m²]) agrees in
    depth with the measurement ``out`` of :func:`triangulate_rays`, within GATE_SIGMAS.

    Compared in inverse depth along the measured viewing direction u from the rig centre m,
    where the measurement's error is Gaussian at any depth: the prior's w_p = 1/((r − m)·u),
    σ_p = √(uᵀPu)/((r − m)·u)², and the interval ŵ ± k·√(σ_ŵ² + σ_p²) — whose upper end is at
    least 2/FAR_M, so that a direction-only measurement agrees with a far prior. A prior behind
    the rig never agrees. This is what a Kalman update in position cannot see: a direction-only
    measurement (depth σ 10⁴ m) leaves the depth of a confident prior where it was — 2 m, say,
    after the target has gone far out — unless the filter starts afresh."""
    m0, m1, m2 = out[17], out[18], out[19]
    u0, u1, u2 = out[20], out[21], out[22]
    z = (r[0] - m0) * u0 + (r[1] - m1) * u1 + (r[2] - m2) * u2
    if not z > MIN_RANGE_M:
        return False
    var = 0.0
    u = (u0, u1, u2)
    for i in range(3):
        for j in range(3):
            var += u[i] * P[i, j] * u[j]
    wp = 1.0 / z
    sp = math.sqrt(max(var, 0.0)) / (z * z)
    s = GATE_SIGMAS * math.sqrt(out[14] * out[14] + sp * sp)
    return out[13] - s <= wp <= max(out[13] + s, 2.0 / FAR_M)


def triangulate(
    cams: tuple[PinholeCamera, PinholeCamera],
    poses: tuple[Pose, Pose],
    uv1: np.ndarray,
    uv2: np.ndarray,
    pixel_sigma_px: float = 0.25,
) -> Triangulation | None:
    """World point [m] seen at ``uv1`` in ``cams[0]`` and ``uv2`` in ``cams[1]``, with its
    uncertainty (the module docstring).

    Args:
        cams: intrinsics of the two cameras.
        poses: ((R_1, p_1), (R_2, p_2)), world ← optical frame, e.g. from
            :meth:`HeadModel.camera_pose`.
        uv1, uv2: pixels (u, v) [px], continuous coordinates.
        pixel_sigma_px: σ of each pixel coordinate [px] the uncertainty assumes.

    Returns:
        The :class:`Triangulation` (for rays that do not meet ahead: a point FAR_M along the
        cyclopean ray, not confident), or None if a pixel is not finite.
    """
    u1, v1 = (float(x) for x in np.asarray(uv1, float).reshape(2))
    u2, v2 = (float(x) for x in np.asarray(uv2, float).reshape(2))
    rows = np.empty((2, 12))
    for i, (R, p) in enumerate(poses):
        rows[i, :9] = np.asarray(R, float).reshape(9)
        rows[i, 9:] = np.asarray(p, float).reshape(3)
    k = [np.array([c.fx, c.fy, c.cx, c.cy], float) for c in cams]
    out = np.empty(OUT_SIZE)
    kind = triangulate_rays(rows, 0, 1, k[0], k[1], u1, v1, u2, v2, float(pixel_sigma_px), out)
    return None if kind == NONE else Triangulation.from_out(kind, out)
