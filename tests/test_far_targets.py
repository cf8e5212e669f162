"""The gaze task at any distance: targets beyond the virtual links' reach (qp_gaze.tasks.gaze).

Measured before the pulled-back law (kinematic sim, exact target, perfect model): 3.7 px at 15 m,
2.9 px at 30 m, 2.5 px at 100 m straight ahead, 5.8 px at 10 m off-axis in qp (soft and strict)
and placo; pinv lost the target from the narrow images beyond 10 m. With it: ≤ 0.004 px in every
mode.
"""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.experiment import run_experiment
from qp_gaze.loop import Loop
from qp_gaze.system import build
from qp_gaze.tasks import TickState
from qp_gaze.tasks.gaze import pull_back, reach_m
from tests.conftest import KINEMATIC, TASKS

EYES = np.array([0.095, 0.0, 1.62])  # between the narrow cameras at rest [m]
DISTANCES_M = (10.0, 15.0, 30.0, 100.0)
# straight ahead and off-axis (0.3 to the left and 0.1 up per metre ahead) at each distance
TARGETS = [EYES + d * np.array(direction) for d in DISTANCES_M
           for direction in ((1.0, 0.0, 0.0), (1.0, 0.3, 0.1))]
MODES = {"qp": ("qp", []), "qp strict": ("qp", ["controller.qp.priority=strict"]),
         "pinv": ("pinv", []), "placo": ("placo", [])}
BOUND_PX = 0.01  # the target is 0.1 px; measured ≤ 0.004 px (placo), ≤ 0.001 px (the others)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_far_targets_are_centred_in_every_mode(mode):
    """Each target held 2 s: from 1.5 s after each step on, both narrow images have it within
    0.01 px of their centre."""
    controller, extra = MODES[mode]
    points = "[" + ",".join(f"[{x:.6f},{y:.6f},{z:.6f}]" for x, y, z in TARGETS) + "]"
    res = run_experiment(TASKS / "default.yaml", [
        *KINEMATIC, "scenario.kind=steps", f"scenario.points_m={points}", "scenario.dwell_s=2.0",
        f"run.duration_s={2.0 * len(TARGETS)}", "run.settle_s=1.5", *extra], mode=controller)
    assert len(res.summary["segments"]) == len(TARGETS)
    for cam in ("left_narrow", "right_narrow"):
        err = res.summary["pixel_error"][cam]
        assert err["not_in_image_ticks"] == 0, (mode, cam)
        assert err["max_px"] <= BOUND_PX, (mode, cam, err)
    if mode == "qp strict":
        # Stage 2 (the secondary tasks in the gaze's null space) stops at its iteration cap, or
        # is inaccurate, on 17 of the 1 600 ticks (their status says so since the caps were
        # made counted fallbacks); those send the gaze-optimal stage-1 command — the images
        # above stay within 0.01 px. Anything else would be a real failure.
        stage2 = [st for st in res.log.status if st.startswith("fallback: stage 2: ")]
        assert res.summary["solver_failures"] == len(stage2) <= 20
    else:
        assert res.summary["solver_failures"] == 0
    assert res.summary["sent_beyond_limits"] == 0


def _state(seed: int):
    s = build(load_config(TASKS / "default.yaml", list(KINEMATIC)), mode="pinv")
    m = s.model
    rng = np.random.default_rng(seed)
    q = m.random_configuration(rng, margin=0.3)
    m.update(q)
    axis = m.camera_pose("left_narrow")[0][:, 2]
    r = EYES + rng.uniform(6.0, 60.0) * axis + rng.normal(0.0, 1.0, 3)
    return s, q, r, rng.normal(0.0, 0.5, 3)


def _error(s, q, r):
    """e(q, r) = r_e − x per eye, stacked: what the rows ask to decay at Kp."""
    m = s.model
    m.update(q)
    x = m.tips()
    e = np.empty_like(x)
    for k in range(len(m.eyes)):
        col = m.n_joints + k
        c = m.camera_pose(m.eyes[k].narrow)[1]
        law = np.empty((4, 3))
        near, far = reach_m(m.lower[col], m.upper[col])
        r_e = law[0] if pull_back(c[0], c[1], c[2], r, near, far, law) else r
        e[3 * k:3 * k + 3] = r_e - x[3 * k:3 * k + 3]
    return e


@pytest.mark.parametrize("seed", range(4))
def test_pulled_back_rows_are_the_derivative_of_the_error(seed):
    """A = −∂e/∂q and b = M·ṙ + Kp·e with M = ∂e/∂r, e = r_e − x: central differences of the
    pulled-back target through pinocchio's kinematics agree with the rows to 1e-6."""
    s, q, r, rdot = _state(seed)
    m = s.model
    m.update(q)
    rows = s.tasks.gaze.rows(m, TickState(q, r, rdot, 0.0))
    e0 = _error(s, q, r)
    h = 1e-6
    dq = np.column_stack([(_error(s, q + h * ei, r) - _error(s, q - h * ei, r)) / (2 * h)
                          for ei in np.eye(m.nq)])
    dr = np.column_stack([(_error(s, q, r + h * ei) - _error(s, q, r - h * ei)) / (2 * h)
                          for ei in np.eye(3)])
    np.testing.assert_allclose(rows.A, -dq, atol=1e-6)
    np.testing.assert_allclose(rows.b, dr @ rdot + s.tasks.gaze.kp * e0, atol=1e-6)
    assert np.max(np.abs(rows.A - m.tips_jacobian())) > 1e-3  # far: not the tips' Jacobian


def test_pull_back_is_smooth_at_its_start_and_stays_in_reach():
    """φ(ρ) = ρ and M = I at ρ₀ (C¹); below ρ₀ nothing is pulled back; φ < ρ∞ at any ρ."""
    near, far = reach_m(0.05, 10.0)
    assert near < far < 10.0
    c = np.array([0.1, -0.2, 1.5])
    u = np.array([2.0, 1.0, -0.5]) / np.linalg.norm([2.0, 1.0, -0.5])
    law = np.empty((4, 3))
    assert not pull_back(*c, c + (near - 1e-9) * u, near, far, law)
    assert pull_back(*c, c + (near + 1e-9) * u, near, far, law)
    np.testing.assert_allclose(law[0], c + near * u, atol=1e-8)
    np.testing.assert_allclose(law[1:], np.eye(3), atol=1e-8)
    for rho in (near * 1.5, far, 100.0, 1e6):
        assert pull_back(*c, c + rho * u, near, far, law)
        phi = float(np.linalg.norm(law[0] - c))
        assert near < phi < far
        np.testing.assert_allclose((law[0] - c) / phi, u, atol=1e-12)  # on the line of sight


def test_strict_priority_leaves_a_far_gaze_untouched_while_nodding():
    """Nodding as a strict secondary task with the target 30 m away: once the virtual lengths
    have run out (the first second asks them for more than their speed limit), the gaze rows get
    exactly what they ask (A·q̇ = b to 1e-6), so the narrow images stay centred (measured
    0.16 px, the kinematic loop's discretisation, as at 1 m)."""
    far = EYES + np.array([30.0, 6.0, 1.5])
    cfg = load_config(TASKS / "nodding.yaml", [
        *KINEMATIC, "controller.qp.priority=strict",
        f"scenario.position_m=[{far[0]},{far[1]},{far[2]}]"])
    s = build(cfg, mode="qp")
    loop = Loop(s)
    worst = 0.0
    for k in range(400):
        q, t = loop.q.copy(), loop.t
        r, rdot = s.scenario.target(t)
        loop.tick()
        if k < 100:
            continue
        s.model.update(q)
        gaze = s.tasks.gaze.rows(s.model, TickState(q, r, rdot, t))
        worst = max(worst, float(np.max(np.abs(gaze.A @ loop.log.qdot[-1] - gaze.b))))
    assert worst <= 1e-6
    uv = np.asarray(loop.log.uv)[200:]
    for cam in ("left_narrow", "right_narrow"):
        i = loop.log.cameras.index(cam)
        assert np.max(np.hypot(uv[:, i, 0] - 320.0, uv[:, i, 1] - 240.0)) < 0.5
    amp = np.ptp(np.asarray(loop.log.q)[200:, 0]) / 2  # and it does nod
    assert amp == pytest.approx(s.tasks.nodding.amplitude_rad, rel=0.15)
