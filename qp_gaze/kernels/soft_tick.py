"""The soft-priority QP of one control tick, assembled (and, for ``boxqp``, solved) in one compiled
call — the per-tick path of :class:`~qp_gaze.controllers.qp.QpController` (soft priority).

From (q, r, ṙ, t) it computes the tips and their Jacobian (:mod:`qp_gaze.kernels.chain`), the
gaze rows b = ṙ + Kp·(r − x_vm), the four secondary tasks' selection rows, and

    H = w_g·JᵀJ + Σᵢ wᵢSᵢᵀSᵢ + λ·diag(W),   g = −w_g·Jᵀb − Σᵢ wᵢSᵢᵀbᵢ,
    lb = clip((q_lo − q)/dt, −v, v),       ub = clip((q_hi − q)/dt, −v, v)   (kernels.safety)

— the same problem as the reference path (TaskSet.secondary_rows + the tasks' ``rows``), to 1e-9
on the recorded runs of tests/test_fast_paths.py. The task laws are those of qp_gaze.tasks
(nodding, joint_limits, teleop, posture — in that order); their parameters are read from the task
objects every tick, so live edits (the web demo's sliders) take effect at once.

Why compiled: in numpy the tick is ~25 small calls at ~1 µs of Python overhead each, which is
most of the time (qp-gaze bench, sections); here the arithmetic is a few hundred flops.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from qp_gaze.kernels import osqp_c
from qp_gaze.kernels.box_qp import solve_box_qp
from qp_gaze.kernels.chain import Chain, tips_jacobian
from qp_gaze.kernels.safety import velocity_bounds
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskSet

BAD_Q, BAD_R, BAD_RDOT = 1, 2, 4  # bits of the "non-finite input" mask


def workspace_size(m: int, n: int) -> int:
    """Floats in the workspace of an m-row gaze task on n variables (see :func:`views`)."""
    return 2 * m + m * n + n * n + 4 * n + n * (n + 1) // 2 + (n + 2) * n


@njit(cache=True)
def views(ws: np.ndarray, m: int, n: int):
    """The tick's arrays inside one workspace (one argument to pass instead of nine):
    x (m), b (m), J (m × n), H (n × n), g (n), bounds (2 × n: lb; ub), qdot (n),
    px (H's upper triangle for OSQP, n(n+1)/2), work (the box QP's, (n + 2) × n)."""
    o = 0
    x = ws[o:o + m]
    o += m
    b = ws[o:o + m]
    o += m
    J = ws[o:o + m * n].reshape((m, n))
    o += m * n
    H = ws[o:o + n * n].reshape((n, n))
    o += n * n
    g = ws[o:o + n]
    o += n
    bounds = ws[o:o + 2 * n].reshape((2, n))
    o += 2 * n
    qdot = ws[o:o + n]
    o += n
    px = ws[o:o + n * (n + 1) // 2]
    o += n * (n + 1) // 2
    work = ws[o:o + (n + 2) * n].reshape((n + 2, n))
    return x, b, J, H, g, bounds, qdot, px, work


@njit(cache=True)
def _finite_mask(q: np.ndarray, r: np.ndarray, rdot: np.ndarray) -> int:
    mask = 0
    for v in q:
        if not math.isfinite(v):
            mask |= BAD_Q
    for v in r:
        if not math.isfinite(v):
            mask |= BAD_R
    for v in rdot:
        if not math.isfinite(v):
            mask |= BAD_RDOT
    return mask


@njit(cache=True)
def _add_row(H: np.ndarray, g: np.ndarray, i: int, b: float, w: float) -> None:
    """One selection row q̇_i ≈ b with weight w: H_ii += w, g_i −= w·b."""
    H[i, i] += w
    g[i] -= w * b


@njit(cache=True)
def assemble(q, r, rdot, p, const, tele_idx, tele_v, rows_f, rows_i, pose, ws) -> int:
    """Fill x, J, b, H, g and bounds = [lb; ub] (:func:`views` of ws) at q. Returns the
    non-finite-input mask (0: all finite; nothing else is computed otherwise).

    p = (t, dt, m, w_gaze, kp, nod_index (−1: off), kn, amplitude, ω, w_nod,
         limits_on, ka, threshold, w_limits, n_joints, w_posture, posture_gain, w_teleop);
    const = [lower; upper; v_max; λ·W; rest] (5 × nq).
    """
    mask = _finite_mask(q, r, rdot)
    if mask:
        return mask
    (t, dt, m, w_gaze, kp, nod_i, kn, amp, omega, w_nod, limits_on, ka, thr, w_lim, n_joints,
     w_post, post_gain, w_tele) = p
    n = q.shape[0]
    x, b, J, H, g, bounds, _, _, _ = views(ws, m, n)
    tips_jacobian(q, rows_f, rows_i, pose, x, J)
    for e in range(m // 3):
        for a in range(3):
            b[3 * e + a] = rdot[a] + kp * (r[a] - x[3 * e + a])
    # H = w_g·JᵀJ (upper triangle, mirrored), g = −w_g·Jᵀb
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += J[k, i] * b[k]
        g[i] = -(w_gaze * s)
        for j in range(i, n):
            s = 0.0
            for k in range(m):
                s += J[k, i] * J[k, j]
            H[i, j] = H[j, i] = w_gaze * s
    if nod_i >= 0:  # nodding: q̇ = Kₙ·(A·sin(ωt) − q)
        _add_row(H, g, nod_i, kn * (amp * math.sin(omega * t) - q[nod_i]), w_nod)
    lower, upper, vmax, damp, rest = const[0], const[1], const[2], const[3], const[4]
    if limits_on:  # retreat beyond threshold·h from the centre, back to that boundary
        for i in range(n_joints):
            c = 0.5 * (lower[i] + upper[i])
            h = 0.5 * (upper[i] - lower[i])
            d = q[i] - c
            if abs(d) >= thr * h:
                v = -ka * (q[i] - (c + np.sign(d) * thr * h))
                if v != 0.0:
                    _add_row(H, g, i, v, w_lim)
    if w_tele > 0.0 and np.any(tele_v != 0.0):  # teleop: q̇_j = v_j
        for k in range(tele_idx.shape[0]):
            _add_row(H, g, tele_idx[k], tele_v[k], w_tele)
    if w_post > 0.0:
        for i in range(n_joints):
            _add_row(H, g, i, post_gain * (rest[i] - q[i]), w_post)
    for i in range(n):
        H[i, i] += damp[i]
    velocity_bounds(q, lower, upper, vmax, dt, bounds[0], bounds[1])
    return 0


@njit(cache=True)
def assemble_and_solve(q, r, rdot, p, const, tele_idx, tele_v, rows_f, rows_i, pose, ws,
                       state, max_iter) -> tuple[int, int]:
    """:func:`assemble`, then the box QP into qdot (clipped into the bounds). Returns (mask,
    iterations or a negative box_qp code)."""
    mask = assemble(q, r, rdot, p, const, tele_idx, tele_v, rows_f, rows_i, pose, ws)
    if mask:
        return mask, 0
    _, _, _, H, g, bounds, qdot, _, work = views(ws, p[2], q.shape[0])
    code = solve_box_qp(H, g, bounds[0], bounds[1], qdot, work, state, max_iter)
    for i in range(qdot.shape[0]):
        qdot[i] = min(max(qdot[i], bounds[0, i]), bounds[1, i])
    return 0, code


@njit  # not cached: it calls OSQP through ctypes (see qp_gaze.kernels.osqp_c)
def assemble_and_solve_osqp(q, r, rdot, p, tele_v, const, tele_idx, rows_f, rows_i, pose, ws,
                            solver, sol_x, info) -> tuple[int, int, int, int, bool]:
    """:func:`assemble`, then OSQP's update + solve; qdot ← its solution clipped into the
    bounds. Returns (mask, OSQP's exit flag, its status_val, its iterations, whether the
    solution is finite)."""
    mask = assemble(q, r, rdot, p, const, tele_idx, tele_v, rows_f, rows_i, pose, ws)
    if mask:
        return mask, 0, 0, 0, True
    _, _, _, H, g, bounds, qdot, px, _ = views(ws, p[2], q.shape[0])
    flag = osqp_c.solve_tick(solver, H, g, bounds, px, px.shape[0])
    finite = True
    for i in range(qdot.shape[0]):
        v = sol_x[i]
        finite = finite and math.isfinite(v)
        qdot[i] = min(max(v, bounds[0, i]), bounds[1, i])
    return 0, flag, info[osqp_c.INFO_STATUS_VAL], info[osqp_c.INFO_ITER], finite


class SoftTick:
    """Buffers and parameters of the compiled soft tick for one (model, tasks, dt, W, λ).

    After :meth:`assemble` (or :meth:`solve`) the views ``x, J, b, H, g, lb, ub`` (and ``qdot``)
    hold this tick's problem; they are overwritten by the next call.
    """

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float, W: np.ndarray,
                 damping: float) -> None:
        self.model, self.tasks, self.dt = model, tasks, float(dt)
        n, m = model.nq, 3 * len(model.eyes)
        columns = {name: i for i, name in enumerate(model.names)}
        self.chain = Chain.from_pinocchio(model.pin_model, columns, model.tip_frame_ids)
        self.const = np.array([model.lower, model.upper, model.velocity_limit, damping * W,
                               model.rest], dtype=float)
        self._nod_index = model.index(tasks.nodding.joint)
        tele = tasks.teleop
        self._tele_idx = np.array([model.index(j) for j in tele.joints], dtype=np.int64)
        self._m = m
        self.ws = np.zeros(workspace_size(m, n))
        self.x, self.b, self.J, self.H, self.g, self.bounds, self.qdot, _, _ = views(
            self.ws, m, n)
        self.lb, self.ub = self.bounds[0], self.bounds[1]
        self._state = np.empty(n, np.int64)
        # the OSQP kernel's arguments that never change, bound to one OsqpC (which this holds,
        # so the C memory its views point into stays alive)
        self._osqp: tuple[osqp_c.OsqpC | None, tuple] = (None, ())

    def _params(self, t: float) -> tuple:
        ts = self.tasks
        nod, lim, post = ts.nodding, ts.joint_limits, ts.posture
        tele = ts.teleop
        return (float(t), self.dt, self._m, float(ts.gaze.weight), float(ts.gaze.kp),
                self._nod_index if nod.mode == "secondary" else -1, float(nod.kn),
                float(nod.amplitude_rad), 2.0 * math.pi * nod.frequency_hz, float(nod.weight),
                bool(lim.enabled), float(lim.ka), float(lim.threshold), float(lim.weight),
                self.model.n_joints, float(post.weight), float(post.gain),
                float(tele.weight))

    def assemble(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float) -> int:
        """Build this tick's problem; returns the non-finite-input mask (BAD_Q | BAD_R | ...)."""
        c = self.chain
        return assemble(q, r, rdot, self._params(t), self.const, self._tele_idx,
                        self.tasks.teleop.velocity_rad_s, c.rows_f, c.rows_i, c.pose, self.ws)

    def solve_osqp(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float,
                   solver: osqp_c.OsqpC) -> tuple[int, int, int, int, bool]:
        """Build and solve with OSQP's C API; see :func:`assemble_and_solve_osqp`."""
        bound, args = self._osqp
        if bound is not solver:
            c = self.chain
            args = (self.const, self._tele_idx, c.rows_f, c.rows_i, c.pose, self.ws,
                    solver.solver, solver.x, solver.info)
            self._osqp = (solver, args)
        return assemble_and_solve_osqp(q, r, rdot, self._params(t),
                                       self.tasks.teleop.velocity_rad_s, *args)

    def solve(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float,
              max_iter: int) -> tuple[int, int]:
        """Build and solve with the compiled box QP; returns (mask, iterations or code < 0)."""
        c = self.chain
        return assemble_and_solve(q, r, rdot, self._params(t), self.const, self._tele_idx,
                                  self.tasks.teleop.velocity_rad_s, c.rows_f, c.rows_i, c.pose,
                                  self.ws,
                                  self._state, max_iter)
