"""Sub-pixel board corners by aligning the whole printed board with the image (ECC).

A pinhole camera — the model of the whole calibration: no distortion — images the flat board
through a homography H (image ← board). Instead of locating each corner from the few pixels
around it, :func:`align` fits H to every pixel of the pattern with ``cv2.findTransformECC``
(the enhanced correlation coefficient of Evangelidis & Psarakis, 2008: invariant to the
image's contrast and brightness): the template is the board's own picture
(:meth:`~qp_gaze.calibration.board.Board.image`) at about the image's scale, cropped
``CROP_SQUARES`` outside the pattern so that the card's edge against the background does not
pull on the fit; the start is the detector's corners; the corners are H·(the template's
corners).

**Shading.** ECC's photometric model is one gain and one offset for the whole template, but a
lit board is not evenly bright: the scene's spotlights make the white squares of a narrow
view ≈ 0.5 % brighter per 100 px down the image (218 → 220 grey levels across the board).
Against a flat template that gradient pulls the homography into a keystone of the same sign
in every view (h₃₂ ≈ 3·10⁻⁴ in normalised coordinates: 0.002 px at a corner) — what a camera
turned about its x axis with its principal point moved the other way by f·h₃₂ ≈ 0.5 px
looks like, which a 22° camera's calibration cannot tell apart: it put the narrow cameras'
cy +0.4–0.6 px off in every head and their focal lengths 0.03–0.04 %. (The same views,
left_narrow of head 0: ideal area-sampled renders, cy −0.02 px; the same with the gradient
imposed, +0.43 px; MuJoCo with the spotlights off, +0.03 px; 38 of its 40 views pulled cy
the same way.) So the template is shaded first (:func:`shaded`): the image warped back onto the
template through the start's H, I(H·p), is fitted by least squares as b + T(p)·(g₀ + g₁·x +
g₂·y) (T ∈ [0, 1] the template, x, y ∈ [−1, 1] across it) over the pixels that lie inside
the image (a card running off the edge: read as black there, one head's cy went 4.5 px
off) and ``SHADING_EDGE_PX`` from the squares' edges (across them the gain fits the blur:
the wide cameras' focal lengths moved 0.05 %), and ECC aligns T·g. A quadratic gain field
was worse (1.5–2 times the corner error). The start's H (SB's corners, ≈ 0.03 px) is close
enough for a smooth field: fitted again after the alignment, it changed nothing.

Measured on MuJoCo renders of one head (140 images, every kind of view of ``qp-gaze
calibrate``), corner error against the true projection, RMS per image, mean: narrow cameras
0.003–0.004 px (``findChessboardCornersSB``: 0.017–0.043 px), wide cameras 0.007–0.012 px
(SB + ``cornerSubPix``: 0.033–0.076 px) — and it does not grow with the board's tilt, where
SB's does (narrow: 0.018 px below 15°, 0.067 px at 40–50°), a tilt-dependent bias that moved
the narrow cameras' principal points by ≈ 1 px.

**Guard**: no alignment (None) when ECC fails or does not converge, the correlation is below
``MIN_CORRELATION``, or a corner moved more than ``MAX_SHIFT_SQUARES`` of a square from the
detector's — the caller keeps the detector's corners then. On a real lens that distorts, the
board's image is no homography: the alignment is then a compromise, like the pinhole model
the calibration fits, and the fit's reprojection RMS shows it.

Pixels: OpenCV's integer-centred convention in and out (as :mod:`~.detect` works inside).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from qp_gaze.calibration.board import Board

CROP_SQUARES = 0.5  # the template reaches this far outside the pattern (into the white border)
TEMPLATE_PX_PER_SQUARE = (12, 48)  # the template's scale: the image's, within these bounds
GAUSS_FILTER_PX = 1  # ECC's smoothing of both images (odd; 1: none)
CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-7)
MIN_CORRELATION = 0.8
MAX_SHIFT_SQUARES = 0.15
SHADING_STEP = 2  # every 2nd row and column of the template enters the shading fit
SHADING_EDGE_PX = 2  # the shading fit keeps this far from the squares' edges [template px]


def shaded(tpl: np.ndarray, gray: np.ndarray, H: np.ndarray) -> np.ndarray:
    """The template ``tpl`` (float32, 0 black … 255 white) under the image's illumination:
    T(p)·(g₀ + g₁·x + g₂·y), the gain field least-squares fitted to I(H·p) ≈ b + T(p)·g(p)
    over the template's pixels that H puts inside the image, ``SHADING_EDGE_PX`` or more from
    a square's edge — the lighting, not the image's blur (``gray``: the image; H: image ←
    template, the ECC warp; x, y ∈ [−1, 1] across the template). ECC is blind to the field's
    overall scale; a blank image gives g ≈ 0, and a template ECC cannot align."""
    h, w = tpl.shape
    inv = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(np.asarray(gray, np.float32), H, (w, h), flags=inv)
    inside = cv2.warpPerspective(np.ones(gray.shape[:2], np.float32), H, (w, h), flags=inv)
    k = SHADING_STEP
    y, x = np.mgrid[0:h:k, 0:w:k].astype(np.float64)
    x, y = 2.0 * x / (w - 1) - 1.0, 2.0 * y / (h - 1) - 1.0
    t = tpl[::k, ::k] / 255.0
    edge = np.ones((2 * SHADING_EDGE_PX + 1,) * 2, np.uint8)
    uniform = cv2.erode(tpl, edge) == cv2.dilate(tpl, edge)  # away from the squares' edges
    use = uniform[::k, ::k] & (inside[::k, ::k] > 0.999)  # the image's border is not black
    A = np.stack([np.ones_like(t), t, t * x, t * y], axis=-1)[use]
    coef = np.linalg.lstsq(A, warped[::k, ::k][use], rcond=None)[0]
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    gain = coef[1] + coef[2] * (2.0 * x / (w - 1) - 1.0) + coef[3] * (2.0 * y / (h - 1) - 1.0)
    return np.ascontiguousarray(tpl * gain, np.float32)


@lru_cache(maxsize=64)
def template(board: Board, px_per_square: int) -> tuple[np.ndarray, np.ndarray]:
    """The pattern's picture (float32, cropped ``CROP_SQUARES`` outside the pattern) and its
    inner corners in it ((n, 2), OpenCV pixels, the board's order): corner (i, j) lies between
    pixels, at ((i + 1)·N + crop − ½, (j + 1)·N + crop − ½), N = ``px_per_square``."""
    n = int(px_per_square)
    margin = round(board.margin_squares * n)
    crop = max(1, round(CROP_SQUARES * n))
    img = board.image(n)
    c = margin - crop
    tpl = np.ascontiguousarray(img[c:img.shape[0] - c, c:img.shape[1] - c], np.float32)
    i, j = np.meshgrid(np.arange(board.cols), np.arange(board.rows))
    corners = np.stack([crop + (i.ravel() + 1) * n - 0.5, crop + (j.ravel() + 1) * n - 0.5],
                       axis=1).astype(np.float32)
    tpl.setflags(write=False)
    corners.setflags(write=False)
    return tpl, corners


def align(gray: np.ndarray, corners: np.ndarray, board: Board, square_px: float
          ) -> np.ndarray | None:
    """The corners (n, 2) [OpenCV px] of the board homography that best explains ``gray``,
    started from the detector's ``corners`` (n, 2) [OpenCV px, the board's order] whose
    squares are ``square_px`` wide; None if the alignment is not trusted (see the module)."""
    lo, hi = TEMPLATE_PX_PER_SQUARE
    tpl, tc = template(board, int(np.clip(round(square_px), lo, hi)))
    start = np.asarray(corners, np.float32).reshape(-1, 2)
    H, _ = cv2.findHomography(tc, start, 0)
    if H is None or not np.all(np.isfinite(H)):
        return None
    H = (H / H[2, 2]).astype(np.float32)
    try:
        cc, H = cv2.findTransformECC(shaded(tpl, gray, H), np.asarray(gray, np.float32), H,
                                     cv2.MOTION_HOMOGRAPHY, CRITERIA, None, GAUSS_FILTER_PX)
    except cv2.error:  # did not converge, or the warp left the image
        return None
    if not (np.isfinite(cc) and cc >= MIN_CORRELATION and np.all(np.isfinite(H))):
        return None
    out = cv2.perspectiveTransform(tc.reshape(-1, 1, 2), H.astype(np.float64)).reshape(-1, 2)
    if np.max(np.linalg.norm(out - start, axis=1)) > MAX_SHIFT_SQUARES * square_px:
        return None
    return out.astype(np.float32)
