"""Primary task: each eye's virtual tip touches the target (paper, II-C).

For every eye e:  ẋ_e = ṙ + Kp·(r − x_vm,e),  with x_vm,e the tip of the virtual link along the
foveal camera's optical axis. Both eyes' rows are stacked (3·n_eyes rows), so the joints they
share — neck and eye tilt — serve both eyes equally (the branching mechanism), while each eye pan
and virtual length serves only its own eye.
"""

from __future__ import annotations

import numpy as np

from qp_gaze.model import HeadModel
from qp_gaze.tasks.base import Task, TaskRows, TickState


class GazeTask(Task):
    """Args:
    weight: task weight (dimensionless).
    kp: position gain Kp [1/s].
    """

    name = "gaze"

    def __init__(self, weight: float, kp: float) -> None:
        self.weight = weight
        self.kp = kp

    def error(self, model: HeadModel, r: np.ndarray) -> np.ndarray:
        """Stacked e = r − x_vm [m], shape (3·n_eyes,)."""
        return np.tile(r, len(model.eyes)) - model.tips()

    def velocity_into(self, x: np.ndarray, r: np.ndarray, rdot: np.ndarray,
                      out: np.ndarray) -> np.ndarray:
        """The rows' b = ṙ + Kp·(r − x_vm) per eye, from the stacked tips x, written into out
        (the same floating-point operations as :meth:`rows`, without tiling)."""
        e = out.reshape(-1, 3)
        np.subtract(r, x.reshape(-1, 3), out=e)
        np.multiply(self.kp, out, out=out)
        np.add(rdot, e, out=e)
        return out

    def rows(self, model: HeadModel, state: TickState) -> TaskRows:
        n = len(model.eyes)
        b = np.tile(state.rdot, n) + self.kp * self.error(model, state.r)
        return TaskRows(model.tips_jacobian(), b, self.weight)
