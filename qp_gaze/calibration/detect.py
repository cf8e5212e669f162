"""Chessboard corners in an image (OpenCV), numbered the same way in every camera.

:func:`detect` runs ``cv2.findChessboardCornersSB`` (the sector-based detector: it found every
board the classic ``findChessboardCorners`` found and more, and localises corners better on
rendered images), then refines the grid by aligning the whole board with the image
(:func:`~qp_gaze.calibration.align.align`: ECC on a homography; 5–10 times smaller corner
errors than SB's on MuJoCo renders, and no bias that grows with the board's tilt). Where the
alignment is not trusted, the detector's corners stay, refined by ``cv2.cornerSubPix`` in a
9 × 9 window on the wide cameras only (measured on MuJoCo renders it halved their corner
error, and doubled the narrow cameras': their squares are 3–4 times larger, the window then
sees one blurred edge).

**Numbering.** A detector may return the grid from either end. The board has an even and an odd
number of squares (:mod:`~qp_gaze.calibration.board`), so the squares diagonally outside the
first and the last corner differ in colour: the grid is reversed unless the one outside corner
0 is the darker, which puts corner k at the same board point in every view of every camera.

**Pixels** are returned in qp_gaze's continuous convention (:mod:`qp_gaze.camera`: pixel (0, 0)
covers [0, 1)²), i.e. OpenCV's integer-centred coordinates + 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qp_gaze.calibration.align import align
from qp_gaze.calibration.board import Board

SUBPIX_WINDOW = (4, 4)  # half size: a 9 × 9 window
SUBPIX_MIN_SQUARE_PX = 16.0  # smaller squares: the window would see more than one corner
SB_FLAGS = cv2.CALIB_CB_ACCURACY
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4)
OPENCV_TO_QP_GAZE_PX = 0.5  # qp_gaze pixel = OpenCV pixel + 0.5


@dataclass(frozen=True)
class Corners:
    """The corners of one board in one image: ``uv`` (n_corners, 2) [px], qp_gaze pixels."""

    uv: np.ndarray
    image_size: tuple[int, int]  # (width, height) [px]
    aligned: bool = False  # refined by aligning the whole board (:mod:`~.align`)

    @property
    def opencv(self) -> np.ndarray:
        """The corners as OpenCV wants them: (n, 1, 2) float32, integer-centred pixels."""
        return (self.uv - OPENCV_TO_QP_GAZE_PX).astype(np.float32).reshape(-1, 1, 2)


def to_gray(image: np.ndarray) -> np.ndarray:
    """An RGB (h × w × 3) or grey (h × w) uint8 image as grey."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    if image.ndim == 2:
        return image
    raise ValueError(f"expected an h × w grey or h × w × 3 RGB image, got shape {image.shape}")


def _sample(gray: np.ndarray, p: np.ndarray) -> float:
    """Mean grey value in a 3 × 3 patch at OpenCV pixel p (clamped to the image)."""
    h, w = gray.shape
    x = int(np.clip(round(float(p[0])), 1, w - 2))
    y = int(np.clip(round(float(p[1])), 1, h - 2))
    return float(gray[y - 1:y + 2, x - 1:x + 2].mean())


def canonical_order(gray: np.ndarray, corners: np.ndarray, board: Board) -> np.ndarray:
    """``corners`` (n, 2) (OpenCV pixels, row-major) in the board's own numbering: reversed if
    the square outside the first corner is lighter than the one outside the last."""
    c = corners.reshape(board.rows, board.cols, 2)
    first = c[0, 0] + 0.5 * (c[0, 0] - c[0, 1]) + 0.5 * (c[0, 0] - c[1, 0])
    last = c[-1, -1] + 0.5 * (c[-1, -1] - c[-1, -2]) + 0.5 * (c[-1, -1] - c[-2, -1])
    if _sample(gray, first) > _sample(gray, last):
        return corners[::-1].copy()
    return corners


def _find(gray: np.ndarray, board: Board) -> np.ndarray | None:
    found, corners = cv2.findChessboardCornersSB(gray, board.pattern_size, flags=SB_FLAGS)
    if not found or corners is None or len(corners) != board.n_corners:
        return None
    return corners.reshape(-1, 2).astype(np.float32)


def square_px(corners: np.ndarray, board: Board) -> float:
    """Median side [px] of the squares between neighbouring corners."""
    c = corners.reshape(board.rows, board.cols, 2)
    sides = np.concatenate([np.linalg.norm(np.diff(c, axis=0), axis=2).ravel(),
                            np.linalg.norm(np.diff(c, axis=1), axis=2).ravel()])
    return float(np.median(sides))


def detect(image: np.ndarray, board: Board, refine_min_square_px: float | None = None,
           roi: tuple[int, int, int, int] | None = None, align_board: bool = True
           ) -> Corners | None:
    """The board's corners in ``image``, or None if the whole board is not found.

    Args:
        image: RGB or grey uint8 image.
        board: the board to look for.
        refine_min_square_px: where the alignment is not trusted (or ``align_board`` is
            off), ``cornerSubPix`` (9 × 9) after the detector when the squares are at least
            this large [px]; None: never (narrow cameras).
        roi: (x0, y0, x1, y1) [px] to search first; the whole image if not found there.
        align_board: refine by aligning the whole board (:mod:`~.align`).
    """
    gray = to_gray(image)
    h, w = gray.shape
    corners = None
    if roi is not None:
        x0, y0 = max(int(roi[0]), 0), max(int(roi[1]), 0)
        x1, y1 = min(int(roi[2]), w), min(int(roi[3]), h)
        if x1 - x0 >= 16 and y1 - y0 >= 16 and (x1 - x0) * (y1 - y0) < 0.8 * w * h:
            found = _find(np.ascontiguousarray(gray[y0:y1, x0:x1]), board)
            if found is not None:
                corners = found + np.array([x0, y0], np.float32)
    if corners is None:
        corners = _find(gray, board)
    if corners is None:
        return None
    corners = canonical_order(gray, corners, board)
    side = square_px(corners, board)
    aligned = align(gray, corners, board, side) if align_board else None
    if aligned is not None:
        corners = aligned
    elif refine_min_square_px is not None and side >= refine_min_square_px:
        corners = cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2), SUBPIX_WINDOW, (-1, -1),
                                   SUBPIX_CRITERIA).reshape(-1, 2)
    return Corners(corners.astype(float) + OPENCV_TO_QP_GAZE_PX, (w, h), aligned is not None)
