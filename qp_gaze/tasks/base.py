"""What every task gives the controllers: rows (A, b) and a weight.

A task asks for A·q̇ ≈ b, with A of shape (m, nq) and b [units of q̇ or m/s] of shape (m,).
The QP minimises Σ wᵢ‖Aᵢq̇ − bᵢ‖²; the pseudoinverse uses the gaze rows as its primary task
and folds the others into the null-space velocity q̇ₙ.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from qp_gaze.model import HeadModel


@dataclass
class TaskRows:
    A: np.ndarray
    b: np.ndarray
    weight: float


@dataclass(slots=True)
class TickState:
    """Everything a task may read this tick (the model is already updated at q)."""

    q: np.ndarray
    r: np.ndarray  # target position, world [m]
    rdot: np.ndarray  # target velocity, world [m/s]
    t: float  # time [s]


class Task(ABC):
    """A source of rows. ``None`` means "nothing to ask this tick"."""

    name: str = "task"
    weight: float

    @abstractmethod
    def rows(self, model: HeadModel, state: TickState) -> TaskRows | None: ...


class SelectionTask(Task):
    """A task whose rows each ask one joint for a velocity, A = S (rows of the identity).

    :meth:`select` gives them as (indices into q, b, weight) — what the controllers' per-tick
    path uses, without building S; :meth:`rows` builds the equivalent :class:`TaskRows`.
    """

    @abstractmethod
    def select(self, model: HeadModel, state: TickState
               ) -> tuple[np.ndarray, np.ndarray, float] | None: ...

    def rows(self, model: HeadModel, state: TickState) -> TaskRows | None:
        sel = self.select(model, state)
        if sel is None:
            return None
        idx, b, w = sel
        return TaskRows(selection(model, idx), b.copy(), w)


def selection(model: HeadModel, indices: list[int] | np.ndarray) -> np.ndarray:
    """Rows of the identity picking joints ``indices`` of q."""
    S = np.zeros((len(indices), model.nq))
    S[np.arange(len(indices)), indices] = 1.0
    return S
