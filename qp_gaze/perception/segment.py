"""Colour segmentation: HSV threshold → connected components → the largest blob's centroid.

Colour space (as :func:`colorsys.rgb_to_hsv`, with H in degrees): for an RGB pixel with
channels in [0, 1], M = max(R, G, B), m = min(R, G, B), Δ = M − m,

    V = M,      S = Δ / M  (0 when M = 0),
    H = 60° · ((G − B)/Δ mod 6)   if M = R,
        60° · ((B − R)/Δ + 2)     if M = G,
        60° · ((R − G)/Δ + 4)     if M = B,      (H = 0 when Δ = 0), H ∈ [0°, 360°).

A pixel is "in" when S and V lie in [low, high] (inclusive) and H lies in the hue interval: if
``hsv_low[0] ≤ hsv_high[0]`` that is [low, high], otherwise the interval wraps through 0°, i.e.
H ≥ low or H ≤ high (e.g. [340°, 20°] for red).

Blobs are 8-connected components of the mask (:func:`scipy.ndimage.label`). The centroid is the
**unweighted** mean of the blob's pixel centres, in continuous pixel coordinates (pixel (i, j)
covers [i, i+1) × [j, j+1), so its centre is (i + 0.5, j + 0.5)):

    u = 0.5 + (1/N) Σ col,      v = 0.5 + (1/N) Σ row.

Unweighted on purpose: MuJoCo renders without multisampling, so blob edges are hard and the
binary mask is already the target's silhouette; weighting by intensity would pull the centroid
towards the lit side of a shaded sphere. (For a sphere off the optical axis the silhouette is an
ellipse whose centre lies slightly outward of the projected sphere centre — a perspective bias
of ≈ f·tanθ·sec²θ·(ρ/d)² px for a sphere of radius ρ at distance d and off-axis angle θ.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

_EIGHT = np.ones((3, 3), dtype=bool)
ROI_MIN_PX = 40  # half-size of the smallest tracking window [px]


@dataclass(frozen=True)
class Blob:
    """The segmented target in one image.

    Attributes:
        uv: centroid (u, v) [px], continuous pixel coordinates (u right, v down).
        pixel_count: number of pixels in the blob.
        bbox: (col_min, row_min, col_max, row_max) [px index], inclusive.
    """

    uv: np.ndarray
    pixel_count: int
    bbox: tuple[int, int, int, int]


def hsv_mask(
    image: np.ndarray,
    hsv_low: Sequence[float],
    hsv_high: Sequence[float],
) -> np.ndarray:
    """Boolean H × W mask of the pixels whose HSV lies inside [hsv_low, hsv_high].

    Args:
        image: H × W × 3 RGB, uint8 (0–255) or float (0–1).
        hsv_low, hsv_high: (H [deg], S [0–1], V [0–1]); the hue interval wraps when
            low > high.

    S and V are tested on the whole image first (cheap); the hue — a division and a branch per
    pixel — is computed only for the pixels that pass.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"expected an H × W × 3 RGB image, got shape {img.shape}")
    h_lo, s_lo, v_lo = (float(x) for x in hsv_low)
    h_hi, s_hi, v_hi = (float(x) for x in hsv_high)
    rgb = img[..., :3]
    if rgb.dtype == np.uint8:
        scale = 255.0
    else:
        scale = 1.0
        rgb = rgb.astype(np.float32, copy=False)
    # Per-channel views + np.maximum: ~30× faster than rgb.max(axis=2) on an interleaved image.
    c0, c1, c2 = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx = np.maximum(np.maximum(c0, c1), c2)
    mn = np.minimum(np.minimum(c0, c1), c2)
    mxf = mx.astype(np.float32) / np.float32(scale)
    delta = (mx - mn).astype(np.float32) / np.float32(scale)  # mx ≥ mn: no uint8 wrap
    # S·V = Δ: test S ∈ [s_lo, s_hi] as Δ ∈ [s_lo·V, s_hi·V] to avoid dividing by V = 0.
    ok = (mxf >= v_lo) & (mxf <= v_hi) & (delta >= s_lo * mxf) & (delta <= s_hi * mxf)
    if s_lo > 0:  # black (V = 0) has S = 0, which the Δ test above would let through
        ok &= mxf > 0
    rows, cols = np.nonzero(ok)
    if rows.size == 0:
        return ok
    px = rgb[rows, cols].astype(np.float32) / np.float32(scale)
    r, g, b = px[:, 0], px[:, 1], px[:, 2]
    m = mxf[rows, cols]
    d = delta[rows, cols]
    with np.errstate(divide="ignore", invalid="ignore"):
        hue = np.where(
            m == r, np.mod((g - b) / d, 6.0),
            np.where(m == g, (b - r) / d + 2.0, (r - g) / d + 4.0),
        ) * 60.0
    hue = np.where(d > 0, hue, 0.0)
    wraps = h_lo > h_hi  # e.g. [340°, 20°]: through 0°
    in_hue = ((hue >= h_lo) | (hue <= h_hi)) if wraps else ((hue >= h_lo) & (hue <= h_hi))
    ok[rows[~in_hue], cols[~in_hue]] = False
    return ok


def segment(
    image: np.ndarray,
    hsv_low: Sequence[float],
    hsv_high: Sequence[float],
    min_blob_px: int,
) -> Blob | None:
    """The largest 8-connected blob of target-coloured pixels, or None.

    Args:
        image: H × W × 3 RGB, uint8 or float in [0, 1].
        hsv_low, hsv_high: colour bounds (H [deg 0–360], S, V [0–1]); H wraps when low > high.
        min_blob_px: the largest blob must have at least this many pixels, else None.

    Returns:
        :class:`Blob` with the unweighted centroid in continuous pixel coordinates (+0.5 on the
        pixel indices); of several equally large blobs, the first in row-major order.
    """
    mask = hsv_mask(image, hsv_low, hsv_high)
    rows, cols = np.nonzero(mask)
    if rows.size < max(int(min_blob_px), 1):
        return None
    # Label only the bounding box of the candidate pixels: the same components, less work.
    r0, r1 = int(rows.min()), int(rows.max()) + 1
    c0, c1 = int(cols.min()), int(cols.max()) + 1
    labels, n = ndimage.label(mask[r0:r1, c0:c1], structure=_EIGHT)
    lab = labels[rows - r0, cols - c0]  # row-major, like np.nonzero
    counts = np.bincount(lab, minlength=n + 1)
    counts[0] = 0
    best = int(np.argmax(counts))
    count = int(counts[best])
    if count < min_blob_px:
        return None
    sel = lab == best
    br, bc = rows[sel], cols[sel]
    uv = np.array([bc.mean() + 0.5, br.mean() + 0.5])
    bbox = (int(bc.min()), int(br.min()), int(bc.max()), int(br.max()))
    return Blob(uv=uv, pixel_count=count, bbox=bbox)


def segment_tracked(
    image: np.ndarray,
    last_bbox: tuple[int, int, int, int] | None,
    hsv_low: Sequence[float],
    hsv_high: Sequence[float],
    min_blob_px: int,
) -> Blob | None:
    """:func:`segment` inside a window around last frame's blob ``last_bbox`` (4× its size,
    half-size ≥ ROI_MIN_PX); the whole image when there was none or the blob touches the
    window's border (it may be cut, or the target may have moved out of it). Coordinates of the
    result are the whole image's."""
    if last_bbox is not None:
        c0, r0, c1, r1 = last_bbox
        half = max(ROI_MIN_PX, 2 * max(c1 - c0 + 1, r1 - r0 + 1))
        cu, cv = (c0 + c1) // 2, (r0 + r1) // 2
        h, w = image.shape[:2]
        x0, y0 = max(cu - half, 0), max(cv - half, 0)
        x1, y1 = min(cu + half + 1, w), min(cv + half + 1, h)
        blob = segment(image[y0:y1, x0:x1], hsv_low, hsv_high, min_blob_px)
        if blob is not None:
            b0, b1, b2, b3 = blob.bbox
            inner = ((b0 > 0 or x0 == 0) and (b1 > 0 or y0 == 0)
                     and (b2 < x1 - x0 - 1 or x1 == w) and (b3 < y1 - y0 - 1 or y1 == h))
            if inner:
                return Blob(uv=blob.uv + np.array([x0, y0], float),
                            pixel_count=blob.pixel_count,
                            bbox=(b0 + x0, b1 + y0, b2 + x0, b3 + y0))
    return segment(image, hsv_low, hsv_high, min_blob_px)
