"""The QP controller: the gaze rows as a least-squares objective, limits as hard bounds.

Soft priority (one QP):

    min_q̇  w_g‖Jq̇ − ẋ‖² + Σᵢ wᵢ‖Aᵢq̇ − bᵢ‖² + λ‖q̇‖²_W
    s.t.   max(−v, (q_lo − q)/dt) ≤ q̇ ≤ min(v, (q_hi − q)/dt)

Strict priority (two stages): stage 1 finds the best gaze velocity the bounds allow — ẋ itself
when the least-norm exact solution fits inside them (or, in the rate window, the one nearest the
last command, or stage 2 run with d = ẋ finds one), else J·q̇₁ from a QP of the gaze rows alone;
stage 2 moves only in the gaze task's null space, q̇ = q̇_p + Z·z (J·Z = 0), minimising the
secondary terms + λ‖q̇‖²_W under the same bounds — so whatever the secondary tasks ask, the gaze
rows get exactly what stage 1 could give them. Two refinements (:class:`GazeSplit`): directions
of JW^(-1/2) with σ ≤ :data:`WEAK_SIGMA` (the vertical disparity of two tips converged on one
target, σ → 0) are not imposed but weighed in stage 2 with the gaze task's weight, as soft
priority weighs them — imposed, their q̇ = (uᵀẋ)/σ and a null space that turns from tick to tick
swapped eye tilt and head pitch for a tick in the rendered nodding run; and after a stage-1 QP,
the joints it holds at a bound the gaze pushes against stay there (in every gaze optimum), so
stage 2 moves only the others instead of crawling along that face of the bounds.
Without active bounds and without secondary tasks, strict gives the W-least-norm q̇ = J#ẋ of
the pseudoinverse (along weak directions damped least squares with λ/w_g), and soft gives damped
least squares with λ_pinv² = λ.

Soft priority runs on a compiled tick (:mod:`qp_gaze.kernels.soft_tick`: kinematics, tasks, H, g and
bounds in one call, then the backend; with ``boxqp`` the solve too) when every task has a
compiled law; otherwise (a task in plain Python) on the numpy rows, said once in the log. Strict
priority runs on the numpy rows. Both read the same laws.

The returned q̇ is projected onto the bounds (a no-op up to the solver's tolerance), so no limit
is ever crossed; the solver's answer before that projection is returned too (``raw_qdot``: what
the loop counts as asked past a limit). When a solver fails, a damped pseudoinverse clipped to
the bounds is sent and counted in :attr:`QpController.fallbacks` (its raw answer is the
unclipped pseudoinverse).

No solve blocks the loop: every solver stops at an iteration cap (``max_iter``; proxsuite's
``proxsuite_max_iter`` × ``proxsuite_max_iter_in``, :mod:`qp_gaze.controllers.backends`), and a
capped solve is a fallback whose status says ``iteration cap reached``. ``max_iter`` is the
budget of one tick: in strict priority the attempt with d = ẋ gets at most half of it, stage 1
what the attempt left, stage 2 what both left (a capped tick reports them all). When stage 2 fails
(capped or not), the gaze-optimal stage-1 command is sent with the status ``fallback: stage 2:
…`` (counted in :attr:`QpController.stage2_skipped`).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from qp_gaze.controllers.backends import (
    BACKENDS,
    CAPPED,
    QpBackend,
    SolverSettings,
    capped,
    osqp_settings,
)
from qp_gaze.controllers.base import Controller, ControlResult, all_finite, clip_into_new
from qp_gaze.controllers.pinv import weighted_pinv
from qp_gaze.errors import NoSolutionFound
from qp_gaze.kernels import box_qp, osqp_c
from qp_gaze.kernels.soft_tick import BAD_Q, BAD_R, BAD_RDOT, NotCompiled, SoftTick
from qp_gaze.model import HeadModel
from qp_gaze.tasks import TaskRows, TaskSet, TickState

log = logging.getLogger(__name__)

# Stage 1 of strict priority: only there to make the QP strictly convex; the null space it
# leaves is decided by stage 2, so it must not bias the gaze rows.
FALLBACK_DAMPING = 0.05  # λ_max and σ threshold of the fallback's damped pseudoinverse
STAGE1_REGULARISATION = 1e-4
STAGE2_SCALING = 10  # OSQP's Ruiz passes in strict priority's stage 2 (its default)
# [rad/s or m/s] a stage-2 answer this far outside the bounds still shows ẋ achievable (the
# solvers' tolerance; the answer is clipped into the bounds like every other)
EXACT_TOL = 1e-6
# [m/s per rad/s, of JW^(-1/2)] directions of the gaze rows with a singular value below this are
# weak: strict priority does not impose them, it weighs them in stage 2 (as soft priority does).
# Two virtual tips converged on one target cannot be moved apart vertically (σ → 0, 1e-8–1e-5 in
# the nodding run); imposed, that direction's q̇ = (uᵀẋ)/σ and the null space left to stage 2
# turn from tick to tick with the rounding of J (rendered nodding: neck roll ±0.17 rad/s, then eye
# tilt and head pitch swapped for a tick). Above ~0.1 the directions move by less than a tenth
# per tick (J changes by ~0.01 a tick) and the weighed answer is within 1 % of the imposed one.
WEAK_SIGMA = 0.1
# [m/s per rad/s·m/s] |∇f| of the gaze rows above which stage 1's q̇ at a bound is pinned there
PIN_GRADIENT = 1e-9


_BOXQP_FAILURES = {box_qp.MAX_ITER_FAILED: CAPPED, box_qp.NOT_CONVEX:
                   "Hessian not positive definite", box_qp.INFEASIBLE: "bounds cross (lb > ub)"}


def _normal_equations(rows: list[TaskRows], nq: int) -> tuple[np.ndarray, np.ndarray]:
    H = np.zeros((nq, nq))
    g = np.zeros(nq)
    for r in rows:
        H += r.weight * (r.A.T @ r.A)
        g -= r.weight * (r.A.T @ r.b)
    return H, g


@dataclasses.dataclass(slots=True)
class GazeSplit:
    """The gaze rows J (m × n) split by the SVD J_F·W_F^(-1/2) = U·S·Vᵀ of their free columns
    F (every joint, or those stage 1 did not pin) at :data:`WEAK_SIGMA`: r strong directions
    (σ > WEAK_SIGMA, imposed exactly by strict priority), the others weak.

    fixed: the pinned joints' q̇ (0 elsewhere); pinv = W^(-1/2)·V_r·S_r⁻¹·U_rᵀ on the rows F
    (n × m, 0 on the pinned rows), so that q̇_p = fixed + pinv·(d − J·fixed) gets J·q̇_p = d on
    the strong directions, W-least-norm on F; Z = W^(-1/2)·V[r:]ᵀ on the rows F (n × (|F| − r)):
    the free joints' null space of the strong directions (J's own null space and its weak
    directions); weak = U[:, r:]ᵀ ((m − r) × m).
    """

    pinv: np.ndarray
    Z: np.ndarray
    weak: np.ndarray
    fixed: np.ndarray

    @classmethod
    def of(cls, J: np.ndarray, W: np.ndarray, pinned: np.ndarray | None = None,
           at: np.ndarray | None = None) -> GazeSplit:
        """``pinned``: joints held at ``at`` (their stage-1 q̇), None: none."""
        m, n = J.shape
        w_is = 1.0 / np.sqrt(W)
        fixed = np.zeros(n)
        if pinned is None or not pinned.any():
            U, S, Vt = np.linalg.svd(J * w_is, full_matrices=True)
            r = int(np.count_nonzero(S > WEAK_SIGMA))
            pinv = (w_is[:, None] * (Vt[:r].T / S[:r])) @ U[:, :r].T
            return cls(pinv, w_is[:, None] * Vt[r:].T, U[:, r:].T, fixed)
        free = ~pinned
        fixed[pinned] = at[pinned]
        wf = w_is[free]
        U, S, Vt = np.linalg.svd(J[:, free] * wf, full_matrices=True)
        r = int(np.count_nonzero(S > WEAK_SIGMA))
        pinv = np.zeros((n, m))
        pinv[free] = (wf[:, None] * (Vt[:r].T / S[:r])) @ U[:, :r].T
        Z = np.zeros((n, int(free.sum()) - r))
        Z[free] = wf[:, None] * Vt[r:].T
        return cls(pinv, Z, U[:, r:].T, fixed)

    def particular(self, J: np.ndarray, d: np.ndarray) -> np.ndarray:
        """q̇_p: the pinned joints at their q̇, J·q̇_p = d on the strong directions."""
        return self.fixed + self.pinv @ (d - J @ self.fixed)


class QpController(Controller):
    """Args (YAML ``controller.qp``):
    solver: ``osqp`` | ``daqp`` | ``proxsuite`` | ``boxqp`` (compiled active set; soft only).
    priority: ``soft`` (weighted sum) | ``strict`` (secondary tasks inside the gaze optimum).
    damping: λ, weight of ‖q̇‖²_W.
    eps_abs, eps_rel, polishing: solver tolerances (polishing: OSQP only).
    max_iter: iteration cap of one tick (OSQP, DAQP, boxqp; strict: all its solves together).
    proxsuite_max_iter, proxsuite_max_iter_in: proxsuite's caps — outer iterations per solve,
        inner iterations per outer one.
    scaling: OSQP's Ruiz equilibration passes on the box-constrained QPs — soft priority and
        strict's stage 1 — (0: off); stage 2 always uses OSQP's default (STAGE2_SCALING).
    """

    name = "qp"

    def __init__(self, model: HeadModel, tasks: TaskSet, dt: float,
                 joint_weights: np.ndarray | None = None, *, solver: str, priority: str,
                 damping: float, eps_abs: float, eps_rel: float, max_iter: int,
                 polishing: bool, scaling: int, proxsuite_max_iter: int,
                 proxsuite_max_iter_in: int) -> None:
        super().__init__(model, tasks, dt, joint_weights)
        if solver not in BACKENDS and solver != "boxqp":
            raise ValueError(f"unknown QP solver {solver!r}; allowed: "
                             f"{sorted([*BACKENDS, 'boxqp'])}")
        if priority not in ("soft", "strict"):
            raise ValueError(f"priority must be 'soft' or 'strict', got {priority!r}")
        if solver == "boxqp" and (priority != "soft" or damping <= 0):
            raise ValueError("solver boxqp needs priority 'soft' and damping > 0")
        self.solver = solver
        self.priority = priority
        self.damping = damping
        if min(max_iter, proxsuite_max_iter, proxsuite_max_iter_in) < 1:
            raise ValueError("iteration caps max_iter, proxsuite_max_iter and "
                             "proxsuite_max_iter_in must be ≥ 1")
        self.settings = SolverSettings(eps_abs, eps_rel, max_iter, polishing, scaling,
                                       proxsuite_max_iter, proxsuite_max_iter_in)
        self.fallbacks = 0
        self.stage2_skipped = 0
        self._tick: SoftTick | None = None
        if priority == "soft":
            try:
                self._tick = SoftTick(model, tasks, self.dt, self.W, damping)
            except NotCompiled as exc:
                log.info("qp soft priority runs on the numpy path: tasks without a compiled "
                         "law: %s", exc)
        self._q_shape = (model.nq,)
        self.reset()

    def reset(self) -> None:
        """New solver workspaces (no warm start). The counters ``fallbacks`` and
        ``stage2_skipped`` are cumulative over the controller's life and are kept."""
        n, m = self.model.nq, 3 * len(self.model.eyes)
        self._reg = np.diag(self.W)
        self._osqp_c = None
        if self.solver == "boxqp":
            self._stage1 = self._stage2 = None
            self._box = (np.empty((n + 2, n)), np.empty(n, np.int64))
            return
        compiled = self._tick is not None
        if self.solver == "osqp" and self.priority == "soft" and compiled and \
                osqp_c.available()[0]:
            # OSQP's C API straight from the compiled tick; the same solver and settings as
            # the pybind backend, which stays for strict priority and other OSQP builds.
            self._osqp_c = osqp_c.OsqpC(n, **osqp_settings(self.settings))
            self._stage1 = self._stage2 = None
            return
        self._stage1 = BACKENDS[self.solver](n, 0, self.settings)
        # strict priority's stage 2: one workspace per null-space dimension k — n − m, plus one
        # per weak gaze direction (GazeSplit; the converged tips' vertical disparity almost
        # always) —, each set up here and warm-started from its own last solve. Its constraints
        # Z·z are dense and unevenly scaled: OSQP needs its equilibration there (nodding,
        # strict: 3.2 px max error without it, 1.5 px with it).
        stage2 = dataclasses.replace(self.settings, scaling=STAGE2_SCALING)
        self._stage2s: dict[int, QpBackend] = (
            {k: BACKENDS[self.solver](k, n, stage2, box=False)
             for k in range(1, n + 1)} if self.priority == "strict" else {})
        self._stage2 = self._stage2s.get(n - m)  # this tick's (None: no null space)

    def _gaze_optimum(self, gaze: TaskRows, split: GazeSplit, lb: np.ndarray, ub: np.ndarray,
                      secondary: list[TaskRows] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray | None]:
        """Stage 1: the best achievable gaze velocity J·q̇₁ under the bounds, and the joints
        stage 2 must keep where q̇₁ has them (None: none).

        If the W-least-norm exact solution J#ẋ — or the exact solution nearest the last command
        sent, q̇_c + J#(ẋ − J·q̇_c), when the bounds hold a rate window around q̇_c — lies inside
        the bounds, ẋ itself is achievable and no QP is needed (this also avoids the
        ill-conditioned stage-1 QP, whose regularisation biases the gaze rows, in the common
        case). J# = ``split.pinv``: exact on the strong directions (both are points of stage 2
        with d = ẋ).

        Else q̇₁ from the stage-1 QP, d = J·q̇₁. Every minimiser of f = ½‖J·q̇ − ẋ‖² in the
        bounds has J·q̇ = d, hence the same gradient ∇f = Jᵀ(d − ẋ), and KKT holds a joint with
        ∇f ≠ 0 at the bound it pushes against: in every gaze optimum. Those are pinned — stage 2
        moves only the others (a thin face of the bounds is otherwise where a first-order
        solver crawls: hostile targets under the rate window ran stage 2 to its cap on 22 % of
        the ticks).
        """
        exact = split.pinv @ gaze.b
        # in the rate window, the exact solution nearest the last command sent (the least-norm
        # one may lie outside the window while ẋ is still achievable)
        c = None if self.last_command is None else np.nan_to_num(self.last_command)
        near = None if c is None else c + split.pinv @ (gaze.b - gaze.A @ c)
        for cand in (exact, near):
            if cand is not None and np.all(cand >= lb) and np.all(cand <= ub):
                self._stage1_raw = cand
                return gaze.b, cand, 0, None
        spent = self._attempted = 0  # iterations of a stage-2 attempt, of the tick's budget
        attempt = self.settings.max_iter // 2  # at most half of it, the rest for stages 1 + 2
        if secondary is not None and self._stage2 is not None and \
                self.last_command is not None and attempt >= 1:
            # neither fits the rate window: ẋ may still be achievable — stage 2 with d = ẋ
            # finds out (exactly on the gaze rows by construction), else the stage-1 QP
            try:
                cand = self._secondary_in_nullspace(gaze, split, gaze.b, secondary, lb, ub,
                                                    attempt)
            except Exception:
                cand = None
            spent = self._attempted = self._stage2.iterations
            if cand is not None and np.all(cand >= lb - EXACT_TOL) and \
                    np.all(cand <= ub + EXACT_TOL):
                self._stage1_raw = self._stage2_answer = cand
                return gaze.b, cand, spent, None
        H, g = _normal_equations([gaze], self.model.nq)
        qdot1 = self._stage1.solve(H + STAGE1_REGULARISATION * self._reg, g, lb, ub,
                                   max_iter=self.settings.max_iter - spent)
        self._stage1_raw = qdot1.copy()
        # Clip so that stage 2 is exactly feasible (q̇₁ itself is a solution of it).
        qdot1 = np.clip(qdot1, lb, ub)
        d = gaze.A @ qdot1
        grad = gaze.A.T @ (d - gaze.b)
        pinned = (((qdot1 <= lb + EXACT_TOL) & (grad > PIN_GRADIENT)) |
                  ((qdot1 >= ub - EXACT_TOL) & (grad < -PIN_GRADIENT)))
        return d, qdot1, self._stage1.iterations + spent, pinned

    def _secondary_in_nullspace(self, gaze: TaskRows, split: GazeSplit, d: np.ndarray,
                                secondary: list[TaskRows], lb: np.ndarray, ub: np.ndarray,
                                max_iter: int) -> np.ndarray:
        """Stage 2: q̇ = q̇_p + Z·z with q̇_p = ``split.pinv``·d (W-least-norm) and Z the null
        space of the strong gaze directions, so those get exactly d whatever z is; z minimises
        the secondary terms + λ‖q̇‖²_W + w_g‖U_wᵀ(J·q̇ − d)‖² (the weak directions, weighted as
        the gaze task is) in the bounds.

        Runs even without secondary rows: λ‖q̇‖²_W then picks the W-least-norm q̇ among the
        gaze optima, as the pseudoinverse does.
        """
        n = self.model.nq
        qdot_p = split.particular(gaze.A, d)
        if self._stage2 is None:
            return qdot_p
        Z = split.Z
        if split.weak.shape[0]:
            secondary = [*secondary, TaskRows(split.weak @ gaze.A, split.weak @ d, gaze.weight)]
        H2, g2 = _normal_equations(secondary, n)
        H2 += self.damping * self._reg
        Hz = Z.T @ H2 @ Z
        gz = Z.T @ (H2 @ qdot_p + g2)
        # Scale the objective to O(1): the solvers' dual tolerances are absolute, and
        # a tiny H (λ alone) would otherwise leave z loose by tolerance/λ.
        scale = 1.0 / max(float(np.max(np.diag(Hz))), 1e-300)
        z = self._stage2.solve(Hz * scale, gz * scale, None, None, Z, lb - qdot_p, ub - qdot_p,
                               max_iter=max_iter)
        return qdot_p + Z @ z

    def step(self, q: np.ndarray, r: np.ndarray, rdot: np.ndarray, t: float) -> ControlResult:
        """One control tick; soft priority on the compiled tick (the model's pinocchio update
        is deferred to whoever reads it next), strict priority and soft priority with a plain
        Python task through :meth:`Controller.step`."""
        if self._tick is None:
            return super().step(q, r, rdot, t)
        start = time.perf_counter()
        k = self._tick
        q, r, rdot = np.asarray(q, float), np.asarray(r, float), np.asarray(rdot, float)
        if q.shape != self._q_shape or r.shape != (3,) or rdot.shape != (3,):
            # compiled code does not check bounds: refuse wrong shapes here
            raise ValueError(f"step needs q of shape {self._q_shape}, r and rdot of shape "
                             f"(3,); got {q.shape}, {r.shape}, {rdot.shape}")
        oc = self._osqp_c
        k.set_twist(self.base_twist)
        if self.last_command is None:
            k.prev[:] = np.nan
        else:
            k.prev[:] = self.last_command
        try:
            if oc is not None:
                mask, flag, status, iters, finite = k.solve_osqp(q, r, rdot, t, oc)
            elif self._stage1 is None:
                mask, code = k.solve(q, r, rdot, t, self.settings.max_iter)
            else:
                mask, code = k.assemble(q, r, rdot, t), 0
        except Exception as exc:  # a fault in compiled code: the problem may be half-built
            self.fallbacks += 1
            return ControlResult(np.zeros(self.model.nq), f"fallback: {type(exc).__name__}: "
                                 f"{exc}; holding", 0, time.perf_counter() - start)
        if mask:
            bad = [n for n, bit in (("q", BAD_Q), ("r", BAD_R), ("rdot", BAD_RDOT)) if mask & bit]
            return ControlResult(np.zeros(self.model.nq), f"fallback: non-finite "
                                 f"{', '.join(bad)}; holding", 0, time.perf_counter() - start)
        self.model.defer_update(q)
        if oc is not None:
            if flag == 0 and status == osqp_c.OSQP_SOLVED and finite:
                # qdot: the kernel's clip of OSQP's x into the bounds; x: OSQP's own answer
                res = ControlResult(k.qdot.copy(), "solved", int(iters),
                                    raw_qdot=oc.x[:self.model.nq].copy())
            else:
                why = (f"osqp exit flag {flag}" if flag else "non-finite solution" if
                       status == osqp_c.OSQP_SOLVED else
                       f"{CAPPED} ({self.settings.max_iter} iterations, n={self.model.nq})"
                       if status == osqp_c.OSQP_MAX_ITER_REACHED else
                       f"{oc.status_text(status)} (n={self.model.nq})")
                res = self._fallback(k.J, k.b, k.lb, k.ub, NoSolutionFound("osqp", why),
                                     int(iters))
        elif self._stage1 is None:
            res = (ControlResult(clip_into_new(k.qdot, k.lb, k.ub), "solved", code,
                                 raw_qdot=k.qdot.copy()) if code >= 0 else
                   self._fallback(k.J, k.b, k.lb, k.ub,
                                  NoSolutionFound("boxqp", _BOXQP_FAILURES[code]),
                                  self.settings.max_iter if code == box_qp.MAX_ITER_FAILED
                                  else 0))
        else:
            try:
                qdot = self._stage1.solve(k.H, k.g, k.lb, k.ub)
                if not all_finite(qdot):
                    raise NoSolutionFound(self.solver, "non-finite solution")
                res = ControlResult(clip_into_new(qdot, k.lb, k.ub), "solved",
                                    self._stage1.iterations, raw_qdot=qdot.copy())
            except Exception as exc:  # any solver fault (status, exception): the safe command
                res = self._fallback(k.J, k.b, k.lb, k.ub, exc, self._stage1.iterations)
        res.solve_time_s = time.perf_counter() - start
        return res

    def _solve(self, state: TickState) -> ControlResult:
        if self.priority == "strict":
            return self._solve_strict(state)
        return self._solve_soft(state)

    def _bounds_of(self, state: TickState) -> tuple[np.ndarray, np.ndarray]:
        """The hard bounds: velocity and position limits ∩ the bounds tasks'."""
        lb, ub = self.velocity_bounds(state.q)
        self.tasks.limit(self.model, state, lb, ub)
        return lb, ub

    def _solve_soft(self, state: TickState) -> ControlResult:
        """Soft priority on the numpy rows (a task without a compiled law): the compiled
        tick's problem, built in Python."""
        lb, ub = self._bounds_of(state)
        gaze = self.tasks.primary_rows(self.model, state)
        H, g = _normal_equations([gaze, *self.tasks.secondary_rows(self.model, state)],
                                 self.model.nq)
        H += self.damping * self._reg
        try:
            if self.solver == "boxqp":
                qdot = np.empty(self.model.nq)
                code = box_qp.solve_box_qp(H, g, lb, ub, qdot, *self._box,
                                           self.settings.max_iter)
                if code < 0:
                    raise NoSolutionFound("boxqp", _BOXQP_FAILURES[code])
                iters = code
            else:
                qdot = self._stage1.solve(H, g, lb, ub)
                iters = self._stage1.iterations
            if not all_finite(qdot):
                raise NoSolutionFound(self.solver, "non-finite solution")
        except Exception as exc:  # any solver fault (status, exception): the safe command
            ran = (self.settings.max_iter if self.solver == "boxqp" and CAPPED in str(exc) else
                   0 if self.solver == "boxqp" else self._stage1.iterations)
            return self._fallback(gaze.A, gaze.b, lb, ub, exc, ran)
        return ControlResult(clip_into_new(qdot, lb, ub), "solved", iters, raw_qdot=qdot)

    def _fallback(self, J: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                  exc: Exception, iterations: int = 0) -> ControlResult:
        """The safe command when the solver fails: a damped pseudoinverse of the gaze rows
        (λ_max = ε = FALLBACK_DAMPING) clipped into the bounds, or holding still if even that is
        not finite. Counted in :attr:`fallbacks`; the next tick tries the solver again.
        ``iterations``: what the failed solve ran (reported in the result)."""
        self.fallbacks += 1
        try:
            Jp, _ = weighted_pinv(J, self.W, FALLBACK_DAMPING, FALLBACK_DAMPING)
            qdot = Jp @ b
        except (np.linalg.LinAlgError, ValueError):
            qdot = np.zeros(self.model.nq)
        if not np.all(np.isfinite(qdot)):
            qdot = np.zeros(self.model.nq)
        what = exc if isinstance(exc, NoSolutionFound) else f"{type(exc).__name__}: {exc}"
        return ControlResult(np.clip(qdot, lb, ub), f"fallback: {what}", int(iterations),
                             raw_qdot=qdot)

    def _solve_strict(self, state: TickState) -> ControlResult:
        """Two stages (see the module docstring), on the plain rows (not the fast soft path)."""
        lb, ub = self._bounds_of(state)
        gaze = self.tasks.primary_rows(self.model, state)
        secondary = self.tasks.secondary_rows(self.model, state)
        status = "solved"
        try:
            self._stage2_answer, self._attempted = None, 0
            split = GazeSplit.of(gaze.A, self.W)
            self._stage2 = self._stage2s.get(split.Z.shape[1])
            d, qdot1, iters, pinned = self._gaze_optimum(gaze, split, lb, ub, secondary)
            if pinned is not None and pinned.any():  # stage 2 on the joints stage 1 left free
                split = GazeSplit.of(gaze.A, self.W, pinned, qdot1)
                self._stage2 = self._stage2s.get(split.Z.shape[1])
            left = self.settings.max_iter - iters  # of the tick's budget (not proxsuite's)
            try:
                if self._stage2_answer is not None:  # stage 2 already ran with d = ẋ
                    qdot = self._stage2_answer
                else:
                    if left < 1 and self._stage2 is not None and self.solver != "proxsuite":
                        raise capped(self.solver, f"stage 1 used the tick's {iters} iterations")
                    qdot = self._secondary_in_nullspace(gaze, split, d, secondary, lb, ub,
                                                        left)
                    iters += self._stage2.iterations if self._stage2 else 0
            except Exception as exc:
                # When bounds pin the gaze optimum, stage 2's feasible set is a thin face that
                # a first-order solver may not converge on (or reach within its cap); q̇₁ is
                # gaze-optimal and safe, so the secondary tasks just sit this tick out.
                self.stage2_skipped += 1
                iters += self._stage2.iterations if self._stage2 and left >= 1 else 0
                what = exc if isinstance(exc, NoSolutionFound) else f"{type(exc).__name__}: {exc}"
                status = f"fallback: stage 2: {what}; gaze-optimal stage-1 command"
                qdot = self._stage1_raw
            if not np.all(np.isfinite(qdot)):
                raise NoSolutionFound(self.solver, "non-finite solution")
        except Exception as exc:  # any solver fault (status, exception): send the safe command
            return self._fallback(gaze.A, gaze.b, lb, ub, exc,
                                  self._attempted + self._stage1.iterations)
        return ControlResult(np.clip(qdot, lb, ub), status, iters, raw_qdot=qdot)
