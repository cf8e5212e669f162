"""Perception of the target from the wide-angle stereo pair (Omrčen & Ude, II-A).

Colour segmentation (:mod:`.segment`) → two-view triangulation with the controller's camera
poses (:mod:`.triangulate`) → constant-velocity Kalman filter (:mod:`.filter`), orchestrated with
target-loss handling by :class:`Perception` (:mod:`.pipeline`).
"""

from qp_gaze.perception.filter import TargetFilter
from qp_gaze.perception.pipeline import Estimate, Observation, Perception, Status
from qp_gaze.perception.segment import Blob, hsv_mask, segment
from qp_gaze.perception.triangulate import triangulate, viewing_ray

__all__ = [
    "Blob",
    "Estimate",
    "Observation",
    "Perception",
    "Status",
    "TargetFilter",
    "hsv_mask",
    "segment",
    "triangulate",
    "viewing_ray",
]
