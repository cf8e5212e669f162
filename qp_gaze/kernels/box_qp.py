"""A compiled primal active-set solver for small, strictly convex, box-constrained QPs:

    minimise ½ xᵀHx + gᵀx   subject to   lb ≤ x ≤ ub        (H ≻ 0, n ≲ 20)

which is what the soft-priority gaze QP is (its only constraints are the velocity bounds). Exact
up to round-off, like DAQP's dual active set (it gives DAQP's solution to ~1e-12 on the recorded
runs, tests/test_kernels.py), and with no tolerance to tune.

Algorithm (Nocedal & Wright, *Numerical Optimization*, 2nd ed., alg. 16.3, for bounds): start at
x = clip(−H⁻¹g) with the clipped entries in the working set W; repeat
  1. solve the equality-constrained QP with x_W fixed at their bounds:
     H_FF·y_F = −(g_F + H_FW·x_W)  (Cholesky of H_FF);
  2. if y ≠ x, step x ← x + α(y − x) with the largest α ≤ 1 that keeps every free entry inside its
     bounds; a blocking entry joins W;
  3. else read the multipliers from the gradient Hx + g (≥ 0 at a lower bound, ≤ 0 at an upper
     one): stop if none has the wrong sign, otherwise free the worst one.
Entries with lb = ub are fixed throughout.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MAX_ITER_FAILED = -1  # the iteration cap was reached
NOT_CONVEX = -2  # H_FF was not positive definite (Cholesky broke down)
INFEASIBLE = -3  # some lb > ub (or not finite)
AT_LOWER, FREE, AT_UPPER, FIXED = -1, 0, 1, 2


@njit(cache=True)
def _solve_free(H: np.ndarray, g: np.ndarray, x: np.ndarray, state: np.ndarray,
                L: np.ndarray, y: np.ndarray) -> bool:
    """y ← x with the free entries replaced by the minimiser over them (x_W held); False if
    H_FF is not positive definite."""
    n = x.shape[0]
    free = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        y[i] = x[i]
        if state[i] == FREE:
            free[m] = i
            m += 1
    if m == 0:
        return True
    # rhs = −(g_F + H_FW·x_W), then L·Lᵀ = H_FF in place, forward and back substitution.
    rhs = L[n]
    for a in range(m):
        i = free[a]
        s = -g[i]
        for j in range(n):
            if state[j] != FREE:
                s -= H[i, j] * x[j]
        rhs[a] = s
    for a in range(m):
        for b in range(a + 1):
            s = H[free[a], free[b]]
            for c in range(b):
                s -= L[a, c] * L[b, c]
            if a == b:
                if not s > 0.0:
                    return False
                L[a, a] = np.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    for a in range(m):
        s = rhs[a]
        for c in range(a):
            s -= L[a, c] * rhs[c]
        rhs[a] = s / L[a, a]
    for a in range(m - 1, -1, -1):
        s = rhs[a]
        for c in range(a + 1, m):
            s -= L[c, a] * rhs[c]
        rhs[a] = s / L[a, a]
    for a in range(m):
        y[free[a]] = rhs[a]
    return True


@njit(cache=True)
def solve_box_qp(H: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray, x: np.ndarray,
                 work: np.ndarray, state: np.ndarray, max_iter: int) -> int:
    """x ← the minimiser. ``work``: (n + 2, n) floats, ``state``: n ints (left holding the final
    working set: AT_LOWER, FREE, AT_UPPER, FIXED). Returns the number of iterations (≥ 0), or
    MAX_ITER_FAILED, NOT_CONVEX, INFEASIBLE."""
    n = x.shape[0]
    L, y = work, work[n + 1]
    for i in range(n):
        if not lb[i] <= ub[i]:
            return INFEASIBLE
        state[i] = FIXED if lb[i] == ub[i] else FREE
        if state[i] == FIXED:
            x[i] = lb[i]
    if not _solve_free(H, g, x, state, L, y):
        return NOT_CONVEX
    for i in range(n):
        if state[i] == FREE:
            if y[i] <= lb[i]:
                x[i], state[i] = lb[i], AT_LOWER
            elif y[i] >= ub[i]:
                x[i], state[i] = ub[i], AT_UPPER
            else:
                x[i] = y[i]
    for it in range(max_iter):
        if not _solve_free(H, g, x, state, L, y):
            return NOT_CONVEX
        moved = False
        for i in range(n):
            if y[i] != x[i]:
                moved = True
                break
        if moved:
            alpha, block = 1.0, -1
            for i in range(n):
                if state[i] == FREE:
                    p = y[i] - x[i]
                    if p < 0.0 and lb[i] - x[i] > alpha * p:
                        alpha, block = (lb[i] - x[i]) / p, i
                    elif p > 0.0 and ub[i] - x[i] < alpha * p:
                        alpha, block = (ub[i] - x[i]) / p, i
            for i in range(n):
                if state[i] == FREE:
                    x[i] = y[i] if block < 0 else x[i] + alpha * (y[i] - x[i])
            if block >= 0:
                if y[block] < x[block]:
                    x[block], state[block] = lb[block], AT_LOWER
                else:
                    x[block], state[block] = ub[block], AT_UPPER
                # round-off may have carried another free entry a hair past its bound
                for i in range(n):
                    if state[i] == FREE:
                        x[i] = min(max(x[i], lb[i]), ub[i])
                continue
        # Multipliers of the working set: μ = ±(Hx + g)_i must be ≥ 0.
        worst, drop = 0.0, -1
        scale = 0.0
        for i in range(n):
            scale = max(scale, abs(g[i]))
        tol = 1e-13 * (1.0 + scale)
        for i in range(n):
            if state[i] == AT_LOWER or state[i] == AT_UPPER:
                grad = g[i]
                for j in range(n):
                    grad += H[i, j] * x[j]
                wrong = -grad if state[i] == AT_LOWER else grad
                if wrong > tol and wrong > worst:
                    worst, drop = wrong, i
        if drop < 0:
            return it + 1
        state[drop] = FREE
    return MAX_ITER_FAILED
