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
        cc, H = cv2.findTransformECC(tpl, np.asarray(gray, np.float32), H,
                                     cv2.MOTION_HOMOGRAPHY, CRITERIA, None, GAUSS_FILTER_PX)
    except cv2.error:  # did not converge, or the warp left the image
        return None
    if not (np.isfinite(cc) and cc >= MIN_CORRELATION and np.all(np.isfinite(H))):
        return None
    out = cv2.perspectiveTransform(tc.reshape(-1, 1, 2), H.astype(np.float64)).reshape(-1, 2)
    if np.max(np.linalg.norm(out - start, axis=1)) > MAX_SHIFT_SQUARES * square_px:
        return None
    return out.astype(np.float32)
