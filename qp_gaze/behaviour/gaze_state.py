"""Where the eyes look: each foveal camera's centre and optical axis, the tips, and the gaze
error to a target — what the saccades, the events and the pixel targets read every tick.

The optical axis of eye e is the direction from its narrow camera's centre to its virtual tip
(the tip lies on the axis, at the virtual length l ≥ l_min > 0), so it needs no camera model;
the **gaze error** of eye e to a point r is the angle between that axis and r − centre_e, the
error "seen from the eyes" (a depth change alone is no error). The cyclopean point is the mean
of the camera centres, the fixation point the mean of the tips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from qp_gaze.model import HeadModel


@dataclass(slots=True)
class GazeState:
    centres: np.ndarray  # (n_eyes, 3) narrow camera centres, world [m]
    axes: np.ndarray  # (n_eyes, 3) unit optical axes, world
    tips: np.ndarray  # (n_eyes, 3) virtual tips, world [m]

    @classmethod
    def of(cls, model: HeadModel, q: np.ndarray | None = None) -> GazeState:
        """The state at q (updates the model's kinematics to q), or — q None — at the
        configuration the model was last updated to: pinocchio's frames, or after the
        compiled control tick's deferred update the eye points of a compiled chain
        (:meth:`HeadModel.eye_points`, ≈ 1 µs; pinocchio stays deferred)."""
        if q is not None:
            model.update(q)
        centres, tips = model.eye_points()
        axes = np.empty_like(centres)
        _unit_axes(centres, tips, axes)
        return cls(centres, axes, tips)

    @property
    def cyclops(self) -> np.ndarray:
        return self.centres.mean(axis=0)

    @property
    def fixation(self) -> np.ndarray:
        return self.tips.mean(axis=0)

    def errors_deg(self, r: np.ndarray) -> list[float]:
        """Per eye, the angle [deg] between its optical axis and its line to r."""
        return _errors_deg(self.centres, self.axes, np.asarray(r, float)).tolist()

    def error_deg(self, r: np.ndarray) -> float:
        """The largest of :meth:`errors_deg`."""
        return _max_error_deg(self.centres, self.axes, np.asarray(r, float))


def angle_deg(a, b) -> float:
    """Angle [deg] between two 3-vectors (0 if either is zero), robust near 0 and 180°."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return math.degrees(math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot))


_angle_deg = njit(cache=True)(angle_deg)  # the same code compiled, for the per-tick kernels


@njit(cache=True)
def _unit_axes(centres: np.ndarray, tips: np.ndarray, out: np.ndarray) -> None:
    """out[e] ← (tips[e] − centres[e]) / ‖tips[e] − centres[e]‖ (n × 3)."""
    for e in range(centres.shape[0]):
        d0, d1, d2 = (tips[e, 0] - centres[e, 0], tips[e, 1] - centres[e, 1],
                      tips[e, 2] - centres[e, 2])
        n = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        out[e, 0], out[e, 1], out[e, 2] = d0 / n, d1 / n, d2 / n


@njit(cache=True)
def _errors_deg(centres: np.ndarray, axes: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Per eye e, :func:`angle_deg` between axes[e] and r − centres[e] [deg]."""
    out = np.empty(centres.shape[0])
    for e in range(centres.shape[0]):
        b = (r[0] - centres[e, 0], r[1] - centres[e, 1], r[2] - centres[e, 2])
        out[e] = _angle_deg(axes[e], b)
    return out


@njit(cache=True)
def _max_error_deg(centres: np.ndarray, axes: np.ndarray, r: np.ndarray) -> float:
    """The largest of :func:`_errors_deg` (as Python's max of them: a NaN only if first)."""
    errors = _errors_deg(centres, axes, r)
    m = errors[0]
    for e in range(1, errors.shape[0]):
        if errors[e] > m:
            m = errors[e]
    return m
