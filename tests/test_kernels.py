"""The compiled kernels against the libraries they replace: pinocchio (kinematics), DAQP (QP)."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.kernels import box_qp
from qp_gaze.kernels.chain import Chain


def test_chain_kinematics_is_pinocchio(head_model):
    m = head_model
    chain = Chain.from_pinocchio(m.pin_model, {n: i for i, n in enumerate(m.names)},
                                 m.tip_frame_ids)
    x, J = np.empty(3 * len(m.eyes)), np.empty((3 * len(m.eyes), m.nq))
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = m.random_configuration(rng)
        m.update(q)
        chain.tips_jacobian(q, x, J)
        assert np.max(np.abs(x - m.tips())) <= 1e-12
        assert np.max(np.abs(J - m.tips_jacobian())) <= 1e-12


def test_chain_rejects_joints_it_cannot_compute():
    import pinocchio as pin

    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ValueError, match=r"ball.*Spherical.*revolute and prismatic"):
        Chain.from_pinocchio(model, {"ball": 0}, [])


def _random_problem(rng, n, fixed=0):
    A = rng.normal(size=(6, n))
    H = A.T @ A + np.diag(rng.uniform(1e-6, 1.0, n))
    g = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e3])
    lb = -rng.uniform(0.0, 2.0, n)
    ub = rng.uniform(0.0, 2.0, n)
    for i in rng.choice(n, fixed, replace=False):
        lb[i] = ub[i] = rng.uniform(-1, 1)
    return H, g, lb, ub


def _daqp(H, g, lb, ub):
    import daqp

    n = len(g)
    x, _, flag, _ = daqp.solve(H, g, np.zeros((0, n)), ub.copy(), lb.copy(),
                               np.zeros(n, dtype=np.int32))
    assert flag == 1
    return np.asarray(x)


@pytest.mark.parametrize("fixed", [0, 2])
def test_box_qp_gives_daqps_solution(fixed):
    rng = np.random.default_rng(fixed)
    n = 9
    work, state, x = np.empty((n + 2, n)), np.empty(n, np.int64), np.empty(n)
    active = 0
    for _ in range(300):
        H, g, lb, ub = _random_problem(rng, n, fixed)
        it = box_qp.solve_box_qp(H, g, lb, ub, x, work, state, 100)
        assert it > 0
        ref = _daqp(H, g, lb, ub)
        scale = 1.0 + np.max(np.abs(ref))
        assert np.max(np.abs(x - ref)) <= 1e-8 * scale
        assert np.all(x >= lb) and np.all(x <= ub)
        active += np.count_nonzero((state == box_qp.AT_LOWER) | (state == box_qp.AT_UPPER))
    assert active > 300  # the bounds were active, often


def test_box_qp_reports_what_it_cannot_solve():
    n = 3
    work, state, x = np.empty((n + 2, n)), np.empty(n, np.int64), np.empty(n)
    lb, ub = -np.ones(n), np.ones(n)
    g = np.array([1.0, -1.0, 0.5])
    not_convex = np.diag([1.0, -1.0, 1.0])
    assert box_qp.solve_box_qp(not_convex, g, lb, ub, x, work, state, 50) == box_qp.NOT_CONVEX
    crossed = ub.copy()
    crossed[1] = -2.0
    assert box_qp.solve_box_qp(np.eye(n), g, lb, crossed, x, work, state, 50) == \
        box_qp.INFEASIBLE
    assert box_qp.solve_box_qp(np.eye(n), g, lb, ub, x, work, state, 0) == \
        box_qp.MAX_ITER_FAILED
    nan_bounds = lb.copy()
    nan_bounds[0] = np.nan
    assert box_qp.solve_box_qp(np.eye(n), g, nan_bounds, ub, x, work, state, 50) == \
        box_qp.INFEASIBLE
