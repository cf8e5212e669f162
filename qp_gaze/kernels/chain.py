"""Compiled forward kinematics of a head's kinematic tree: tip positions and their Jacobians.

The per-tick path of the soft QP needs only x_vm (the virtual tips) and ∂x_vm/∂q. pinocchio gives
them in ~5 µs, most of it Python-binding overhead; this kernel computes the same numbers in a
fraction of a microsecond from a table extracted once from the pinocchio model (tested against
pinocchio to 1e-12 in tests/test_kernels.py).

Table (:class:`Chain`), one row per joint in pinocchio's order (parents first), then one row per
tip frame:

    rows_f[k] = [R (3×3, row-major), p (3), axis (3)]   placement in the parent row's frame [m]
    rows_i[k] = [parent row (−1: world), kind (REVOLUTE | PRISMATIC | FIXED), column in q]

The pose of row k in the world is  T_k = T_parent · placement_k · motion_k(q_col), with motion a
rotation of q [rad] about ``axis`` (revolute), a translation of q [m] along it (prismatic), or
nothing (fixed: the tip frames). The Jacobian column of joint j for a tip at p is
a_j × (p − p_j) (revolute) or a_j (prismatic), a_j the joint axis in the world — world-aligned,
as pinocchio's LOCAL_WORLD_ALIGNED.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

REVOLUTE, PRISMATIC, FIXED = 0, 1, 2
_KINDS = {"RX": (REVOLUTE, (1.0, 0.0, 0.0)), "RY": (REVOLUTE, (0.0, 1.0, 0.0)),
          "RZ": (REVOLUTE, (0.0, 0.0, 1.0)), "PX": (PRISMATIC, (1.0, 0.0, 0.0)),
          "PY": (PRISMATIC, (0.0, 1.0, 0.0)), "PZ": (PRISMATIC, (0.0, 0.0, 1.0))}


@dataclass(frozen=True)
class Chain:
    """The kinematic table of one head (see the module docstring) and its pose buffer."""

    rows_f: np.ndarray  # (n_rows, 15)
    rows_i: np.ndarray  # (n_rows, 3) int64
    n_tips: int
    pose: np.ndarray  # (n_rows + 2, 12): world poses [R, p]; the last two rows are scratch

    @classmethod
    def from_pinocchio(cls, model: pin.Model, q_columns: dict[str, int],
                       tip_frames: list[int]) -> Chain:
        """Extract the table. ``q_columns``: joint name → column in q (every joint of the model);
        ``tip_frames``: frame ids of the tips, in the order of the stacked x.

        Raises ValueError for joints other than 1-DOF revolute or prismatic ones."""
        rows_f, rows_i = [], []
        for j in range(1, model.njoints):
            short = model.joints[j].shortname().removeprefix("JointModel")
            if short in _KINDS:
                kind, axis = _KINDS[short]
            elif short in ("RevoluteUnaligned", "PrismaticUnaligned"):
                kind = REVOLUTE if short.startswith("Revolute") else PRISMATIC
                axis = tuple(np.asarray(model.joints[j].extract().axis, float))
            else:
                raise ValueError(f"joint {model.names[j]!r} is a {short} joint; the compiled "
                                 "kinematics handles 1-DOF revolute and prismatic joints")
            M = model.jointPlacements[j]
            rows_f.append(np.concatenate([M.rotation.reshape(-1), M.translation, axis]))
            rows_i.append((model.parents[j] - 1, kind, q_columns[model.names[j]]))
        for fid in tip_frames:
            f = model.frames[fid]
            M = f.placement
            rows_f.append(np.concatenate([M.rotation.reshape(-1), M.translation, np.zeros(3)]))
            rows_i.append((f.parentJoint - 1, FIXED, -1))
        n = len(rows_f)
        return cls(np.array(rows_f, float), np.array(rows_i, np.int64), len(tip_frames),
                   np.zeros((n + 2, 12)))

    def tips_jacobian(self, q: np.ndarray, x: np.ndarray, J: np.ndarray) -> None:
        """x ← stacked tip positions [m], J ← their Jacobian (3·n_tips × nq), at q."""
        tips_jacobian(q, self.rows_f, self.rows_i, self.pose, x, J)

    def tip_points(self, q: np.ndarray, out: np.ndarray) -> None:
        """out ← the tips' world positions [m] at q, (n_tips, 3) (no Jacobians)."""
        tip_points(q, self.rows_f, self.rows_i, self.pose, out)


@njit(cache=True)
def _compose(A: np.ndarray, a: int, B: np.ndarray, b: int, out: np.ndarray, o: int) -> None:
    """out[o] = A[a]·B[b] for poses stored as rows [R (row-major), p] (rows, not slices:
    numba builds no array views in the inner loop)."""
    for i in range(3):
        a0, a1, a2 = A[a, 3 * i], A[a, 3 * i + 1], A[a, 3 * i + 2]
        for j in range(3):
            out[o, 3 * i + j] = a0 * B[b, j] + a1 * B[b, 3 + j] + a2 * B[b, 6 + j]
        out[o, 9 + i] = a0 * B[b, 9] + a1 * B[b, 10] + a2 * B[b, 11] + A[a, 9 + i]


@njit(cache=True)
def _motion(kind: int, rows_f: np.ndarray, k: int, s: float, out: np.ndarray, o: int) -> None:
    """out[o] = the joint's own motion by s [rad or m] as a pose (Rodrigues for revolute
    joints about rows_f[k]'s axis)."""
    for i in range(12):
        out[o, i] = 0.0
    out[o, 0] = out[o, 4] = out[o, 8] = 1.0
    x, y, z = rows_f[k, 12], rows_f[k, 13], rows_f[k, 14]
    if kind == REVOLUTE:
        c, sn = np.cos(s), np.sin(s)
        v = 1.0 - c
        out[o, 0], out[o, 1], out[o, 2] = c + v * x * x, v * x * y - sn * z, v * x * z + sn * y
        out[o, 3], out[o, 4], out[o, 5] = v * x * y + sn * z, c + v * y * y, v * y * z - sn * x
        out[o, 6], out[o, 7], out[o, 8] = v * x * z - sn * y, v * y * z + sn * x, c + v * z * z
    elif kind == PRISMATIC:
        out[o, 9], out[o, 10], out[o, 11] = x * s, y * s, z * s


@njit(cache=True)
def forward(q: np.ndarray, rows_f: np.ndarray, rows_i: np.ndarray, pose: np.ndarray) -> None:
    """pose[k] ← the world pose [R (row-major), p] of every row k at q (forward kinematics
    only: e.g. camera frames added as tip rows)."""
    n_rows = rows_f.shape[0]
    motion, local = n_rows, n_rows + 1  # the two scratch rows of pose
    for k in range(n_rows):
        parent, kind, col = rows_i[k, 0], rows_i[k, 1], rows_i[k, 2]
        # T_k = T_parent · placement_k · motion_k
        if parent < 0:
            for i in range(12):
                pose[local, i] = rows_f[k, i]
        else:
            _compose(pose, parent, rows_f, k, pose, local)
        if kind == FIXED:
            for i in range(12):
                pose[k, i] = pose[local, i]
        else:
            _motion(kind, rows_f, k, q[col], pose, motion)
            _compose(pose, local, pose, motion, pose, k)


@njit(cache=True)
def tip_points(q: np.ndarray, rows_f: np.ndarray, rows_i: np.ndarray, pose: np.ndarray,
               out: np.ndarray) -> None:
    """:func:`forward` at q, then out[e] ← the position [m] of tip e (the last out.shape[0]
    rows). Into an array the caller made: a numba-made array costs more to hand back to
    Python than the kinematics."""
    forward(q, rows_f, rows_i, pose)
    k0 = rows_f.shape[0] - out.shape[0]
    for e in range(out.shape[0]):
        for i in range(3):
            out[e, i] = pose[k0 + e, 9 + i]


@njit(cache=True)
def tips_jacobian(q: np.ndarray, rows_f: np.ndarray, rows_i: np.ndarray, pose: np.ndarray,
                  x: np.ndarray, J: np.ndarray) -> None:
    """See :meth:`Chain.tips_jacobian`; ``pose`` receives every row's world pose."""
    n_rows = rows_f.shape[0]
    forward(q, rows_f, rows_i, pose)
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            J[i, j] = 0.0
    n_tips = x.shape[0] // 3
    for e in range(n_tips):
        k = n_rows - n_tips + e
        px, py, pz = pose[k, 9], pose[k, 10], pose[k, 11]
        x[3 * e], x[3 * e + 1], x[3 * e + 2] = px, py, pz
        point_jacobian(rows_f, rows_i, pose, rows_i[k, 0], px, py, pz, J, 3 * e)


@njit(cache=True)
def point_jacobian(rows_f: np.ndarray, rows_i: np.ndarray, pose: np.ndarray, node: int,
                   px: float, py: float, pz: float, J: np.ndarray, r0: int) -> None:
    """J[r0:r0 + 3, col_j] ← ∂p/∂q_j for a point p = (px, py, pz) [m] (world) moved rigidly by
    row ``node`` and its ancestors: a_j × (p − p_j) for a revolute joint j, a_j for a prismatic
    one (world-aligned). Columns of other joints are left as they are. ``pose`` holds the world
    poses of :func:`tips_jacobian`'s last call.

    A tip's Jacobian starts at the tip's parent row; the Jacobian of the optical centre of the
    camera a virtual link slides out of starts one row higher, above the virtual joint."""
    while node >= 0:
        kind, col = rows_i[node, 1], rows_i[node, 2]
        if kind != FIXED:
            b0, b1, b2 = rows_f[node, 12], rows_f[node, 13], rows_f[node, 14]
            ax0 = pose[node, 0] * b0 + pose[node, 1] * b1 + pose[node, 2] * b2
            ax1 = pose[node, 3] * b0 + pose[node, 4] * b1 + pose[node, 5] * b2
            ax2 = pose[node, 6] * b0 + pose[node, 7] * b1 + pose[node, 8] * b2
            if kind == REVOLUTE:
                dx, dy, dz = px - pose[node, 9], py - pose[node, 10], pz - pose[node, 11]
                J[r0, col] = ax1 * dz - ax2 * dy
                J[r0 + 1, col] = ax2 * dx - ax0 * dz
                J[r0 + 2, col] = ax0 * dy - ax1 * dx
            else:
                J[r0, col], J[r0 + 1, col], J[r0 + 2, col] = ax0, ax1, ax2
        node = rows_i[node, 0]
