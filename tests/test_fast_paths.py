"""The fast control tick gives the q̇ of the reference implementation (to 1e-9).

``tests/data/fast_paths_reference.npz`` was written by the implementation *before* the tick was
optimised (``python -m tests.test_fast_paths --record``): two recorded runs (the benchmark's
nodding scenario with the head-pitch limit active, and the joint-limit scenario with every
secondary task, non-uniform joint weights and random out-of-reach targets), their states
(q, r, ṙ, t), and the q̇ every controller — pinv, placo, qp soft and strict on OSQP, DAQP and
proxsuite — returned when that state sequence was replayed to a fresh controller. The test replays
the same sequences to today's controllers.

When the gaze law changed on purpose for targets beyond the virtual links' reach (the 100 m
random targets, 15 ticks per case; qp_gaze.tasks.gaze), the q̇ were replayed again from the same
states: in full for every variant but soft OSQP (the exact solvers' other ticks did not move
beyond 1e-10; strict OSQP's warm starts carry a far tick's solution into the next ones), and on
the far ticks only for soft OSQP, whose other ticks stay those of the numpy reference.

``--record`` refuses a dirty work tree and stores the commit that recorded the fixture
(``recorded_by``), which :func:`test_the_fixture_names_the_commit_that_recorded_it` reports.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.system import build

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = Path(__file__).resolve().parent / "data" / "fast_paths_reference.npz"
TOL = 1e-9
# Strict OSQP replays the fixture's problems exactly, but its ADMM iterations amplify the last
# bits in which one CPU's vector paths (numpy, OSQP's own) round differently from another's:
# recorded on an Intel Xeon (where it replays within 1e-9), it replays to 2.2e-6 rad/s on an
# AMD EPYC with AVX-512: a first-order answer is defined to its stopping tolerances, not to the
# last bit. The exact solvers hold 1e-9.
TOL_VARIANT = {"qp_strict_osqp": 1e-5}

# The benchmark's scenario: nodding as a secondary task while the target moves on the vertical
# sinusoid of the joint-limit experiment into the tightened head-pitch limit.
KINEMATIC = ["sim.kind=kinematic", "perception.mode=truth"]
LIMITED = [*KINEMATIC, "limits.position_rad.head_pitch=[-0.2,0.2]", "scenario.kind=sinusoid",
           "scenario.position_m=[1.095,0.0,1.62]", "scenario.amplitude_m=[0.0,0.0,1.0]",
           "scenario.frequency_hz=0.5"]
CASES = {
    "nodding_limited": ("nodding.yaml", LIMITED),
    "all_tasks": ("joint_limits.yaml", [
        *KINEMATIC, "tasks.nodding.mode=secondary", "scenario.frequency_hz=0.5",
        "tasks.teleop.velocity_rad_s=[0.1,0.0,-0.05]",
        "controller.joint_weights={neck_yaw: 3.0, left_eye_pan: 0.5}"]),
}
LOOP_TICKS, RANDOM_TICKS = 150, 50
# The solver settings the fixture was recorded with (since then OSQP's default scaling is 0;
# test_osqp_without_scaling_is_as_accurate checks that change on its own; max_iter, now one
# tick's budget — strict priority's stages share it —, was each solve's).
RECORDED_SETTINGS = ["controller.qp.scaling=10", "controller.qp.max_iter=4000"]
# proxsuite on strict priority's stage 2 took 10–30 s per tick (in its C solve) from tick 151 of
# all_tasks with its own caps — a property of the reference too, so it was recorded on the ticks
# before that; it is capped now (tests/test_solver_caps.py replays those ticks).
TICKS = {"qp_strict_proxsuite": 110}
VARIANTS = ["pinv", "placo"] + [f"qp_{p}_{s}" for p in ("soft", "strict")
                                 for s in ("osqp", "daqp", "proxsuite")]
# OSQP is a first-order method: its q̇ is defined only to its tolerance, and a round-off change in
# the problem (the compiled assembly differs from numpy's in the last bits) moves it within that
# tolerance — up to 1e-3 rad/s along directions that only λ = 1e-6 weighs. Its fast path is
# checked on the problem itself (test_compiled_assembly_is_the_reference_problem) and on the
# optimality of its q̇ (test_osqp_fast_tick_is_as_optimal_as_the_reference).
EXACT_VARIANTS = [v for v in VARIANTS if v != "qp_soft_osqp"]
# the compiled box QP is exact, like DAQP: it must give DAQP's recorded q̇
NEW_VARIANTS = {"qp_soft_boxqp": "qp_soft_daqp"}


def _build(case: str, variant: str, settings: tuple[str, ...] = ()):
    path, overrides = CASES[case]
    mode, extra = variant, []
    if variant.startswith("qp_"):
        _, priority, solver = variant.split("_")
        mode = "qp"
        extra = [f"controller.qp.priority={priority}", f"controller.qp.solver={solver}",
                 *RECORDED_SETTINGS]
    if variant == "placo":  # placo has no per-joint weights (it ignored them when recorded)
        overrides = [o for o in overrides if not o.startswith("controller.joint_weights")]
    return build(load_config(ROOT / "tasks" / path, [*overrides, *extra, *settings]), mode=mode,
                 sim="kinematic")


def record_states(case: str) -> dict[str, np.ndarray]:
    """A closed-loop run of qp (soft, OSQP), then random targets — in front, behind, inside the
    head, far away — from where it ended (fallbacks, stage-1 QPs, saturated bounds)."""
    s = _build(case, "qp_soft_osqp")
    m, dt = s.model, s.controller.dt
    q = s.q0.copy()
    qs, rs, rds, ts = [], [], [], []
    rng = np.random.default_rng(11)
    eye = None
    for k in range(LOOP_TICKS + RANDOM_TICKS):
        t = k * dt
        if k < LOOP_TICKS:
            r, rdot = s.scenario.target(t)
        else:
            if eye is None:
                m.update(q)
                eye = m.tips()[:3]
            r = eye + [rng.uniform([0.3, -1, -1], [4, 1, 1]),
                       rng.uniform([-3, -1, -1], [-0.3, 1, 1]),
                       rng.normal(0, 0.03, 3), 100.0 * rng.normal(size=3)][k % 4]
            rdot = rng.normal(0, 0.5, 3)
        qs.append(q.copy())
        rs.append(np.array(r, float))
        rds.append(np.array(rdot, float))
        ts.append(t)
        res = s.controller.step(q, r, rdot, t)
        q = np.clip(q + res.qdot * dt, m.lower, m.upper)
    return {"q": np.array(qs), "r": np.array(rs), "rdot": np.array(rds), "t": np.array(ts)}


def replay(case: str, variant: str, states: dict[str, np.ndarray],
           settings: tuple[str, ...] = ()) -> tuple[np.ndarray, list]:
    ctrl = _build(case, variant, settings).controller
    out, status = [], []
    n = TICKS.get(variant, len(states["t"]))
    for q, r, rdot, t in zip(states["q"][:n], states["r"][:n], states["rdot"][:n],
                             states["t"][:n], strict=True):
        res = ctrl.step(q.copy(), r, rdot, float(t))
        out.append(np.array(res.qdot, dtype=float))
        status.append(res.status)
    return np.array(out), status


def recording_commit(repo: Path = ROOT) -> str:
    """The commit the work tree is at, which is what records the fixture.

    Raises:
        SystemExit: the tree has changes (tracked or untracked, outside the fixture itself) —
            the fixture would come from code no commit holds — or is not a git work tree.
    """
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                              text=True).stdout

    try:
        dirty = [line for line in git("status", "--porcelain").splitlines()
                 if not line[3:].endswith(FIXTURE.name)]
        commit = git("rev-parse", "HEAD").strip()
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(f"--record needs a git work tree: {exc}") from None
    if dirty:
        raise SystemExit("--record refuses a dirty work tree (commit first, so that the fixture "
                         "names the code that recorded it):\n" + "\n".join(dirty))
    return commit


def record(path: Path = FIXTURE) -> None:
    data: dict[str, np.ndarray] = {"recorded_by": np.array(recording_commit())}
    for case in CASES:
        states = record_states(case)
        for k, v in states.items():
            data[f"{case}/{k}"] = v
        for variant in VARIANTS:
            qdot, status = replay(case, variant, states)
            data[f"{case}/{variant}/qdot"] = qdot
            data[f"{case}/{variant}/solved"] = _solved(status)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURE) as f:
        return dict(f)


def _solved(status: list[str]) -> np.ndarray:
    """Which ticks sent an optimum, as the fixture's ``solved`` flags count them: a failed
    strict stage 2 ('fallback: stage 2: …', the gaze-optimal stage-1 command) was 'solved'
    when the fixture was recorded."""
    return np.array([s == "solved" or s.startswith("fallback: stage 2:") for s in status])


def _states(reference, case):
    return {k: reference[f"{case}/{k}"] for k in ("q", "r", "rdot", "t")}


@pytest.mark.parametrize("variant", EXACT_VARIANTS + sorted(NEW_VARIANTS))
@pytest.mark.parametrize("case", sorted(CASES))
def test_fast_tick_gives_the_reference_qdot(reference, case, variant):
    qdot, status = replay(case, variant, _states(reference, case))
    recorded = NEW_VARIANTS.get(variant, variant)
    ref = reference[f"{case}/{recorded}/qdot"]
    assert qdot.shape == ref.shape
    err = np.max(np.abs(qdot - ref), axis=1)
    assert np.max(err) <= TOL_VARIANT.get(variant, TOL), (
        f"{case}/{variant}: tick {int(np.argmax(err))} differs by {np.max(err):.3g}")
    assert np.array_equal(_solved(status), reference[f"{case}/{recorded}/solved"])


def reference_problem(s, q, r, rdot, t):
    """The soft QP as the reference path builds it: pinocchio kinematics, the tasks' rows,
    normal equations."""
    from qp_gaze.controllers.qp import _normal_equations
    from qp_gaze.tasks import TickState

    c, m = s.controller, s.model
    m.update(q)
    st = TickState(q=q, r=r, rdot=rdot, t=t)
    rows = [s.tasks.gaze.rows(m, st), *s.tasks.secondary_rows(m, st)]
    H, g = _normal_equations(rows, m.nq)
    H += c.damping * np.diag(c.W)
    lb, ub = c.velocity_bounds(q)
    return H, g, lb, ub, m.tips(), rows[0].A  # the gaze rows: J_x within reach


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_assembly_is_the_reference_problem(reference, case):
    """Kinematics, tasks, H, g and bounds of the compiled tick against the reference path, on
    every recorded state (limits active, every secondary task, far and hostile targets)."""
    s = _build(case, "qp_soft_osqp")
    k = s.controller._tick
    st = _states(reference, case)
    worst = 0.0
    for q, r, rdot, t in zip(st["q"], st["r"], st["rdot"], st["t"], strict=True):
        assert k.assemble(q, r, rdot, float(t)) == 0
        H, g, lb, ub, x, J = reference_problem(s, q, r, rdot, float(t))
        for fast, ref in ((k.H, H), (k.g, g), (k.lb, lb), (k.ub, ub), (k.x, x), (k.J, J)):
            worst = max(worst, float(np.max(np.abs(fast - ref)) / (1.0 + np.max(np.abs(ref)))))
    assert worst <= 1e-13


@pytest.mark.parametrize("settings", [(), ("controller.qp.scaling=0",)],
                         ids=["recorded settings", "default scaling 0"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_osqp_fast_tick_is_as_optimal_as_the_reference(reference, case, settings):
    """Measured on the reference problem: the fast OSQP tick's objective is within OSQP's
    tolerance of the exact optimum (DAQP's recorded q̇), as the reference OSQP tick's was —
    with the recorded settings, and with today's default (no equilibration)."""
    st = _states(reference, case)
    qdot, status = replay(case, "qp_soft_osqp", st, settings)
    solved_fast = _solved(status)
    solved_ref = reference[f"{case}/qp_soft_osqp/solved"]
    # the closed loop solves exactly as recorded; on the hostile targets a solve that needed
    # thousands of iterations may now stop at max_iter (or now converge): at most two such
    assert np.array_equal(solved_fast[:LOOP_TICKS], solved_ref[:LOOP_TICKS])
    assert np.count_nonzero(solved_fast != solved_ref) <= 2
    s = _build(case, "qp_soft_osqp")
    ref, exact = reference[f"{case}/qp_soft_osqp/qdot"], reference[f"{case}/qp_soft_daqp/qdot"]
    gap_fast, gap_ref = [], []
    solved = solved_fast & solved_ref & reference[f"{case}/qp_soft_daqp/solved"]
    for k, (q, r, rdot, t) in enumerate(zip(st["q"], st["r"], st["rdot"], st["t"], strict=True)):
        H, g, lb, ub, _, _ = reference_problem(s, q, r, rdot, float(t))
        assert np.all(qdot[k] >= lb) and np.all(qdot[k] <= ub)
        if not solved[k]:  # a fallback tick: a damped pseudoinverse, not an optimum
            continue

        def f(x, H=H, g=g):
            return 0.5 * x @ H @ x + g @ x

        scale = 1.0 + abs(f(exact[k]))
        gap_fast.append((f(qdot[k]) - f(exact[k])) / scale)
        gap_ref.append((f(ref[k]) - f(exact[k])) / scale)
    assert max(gap_fast) <= 10 * max(gap_ref) + 1e-12, (max(gap_fast), max(gap_ref))


def test_the_recorded_runs_exercise_the_bounds(reference):
    """The fixture is only worth something if limits are active in it: head pitch's q̇ sits on
    its position bound (the braking bound toward the ±0.2 rad limit, below the speed limit) in
    many recorded ticks."""
    case = "nodding_limited"
    q = reference[f"{case}/q"]
    s = _build(case, "qp_soft_osqp")
    i = s.model.index("head_pitch")
    qdot = reference[f"{case}/qp_soft_osqp/qdot"]
    vmax = s.model.velocity_limit[i]
    on_bound = 0
    for qk, vk in zip(q, qdot, strict=True):
        lb, ub = s.controller.velocity_bounds(qk)
        for b in (lb[i], ub[i]):
            on_bound += abs(vk[i] - b) < 1e-7 and abs(b) < vmax - 1e-9
    assert on_bound >= 10


def test_the_fixture_names_the_commit_that_recorded_it(reference):
    """--record stores the commit of a clean tree; this reports it (and that HEAD descends
    from it)."""
    if "recorded_by" not in reference:
        pytest.xfail("the fixture predates commit stamping: re-record it on a clean tree "
                     "(python -m tests.test_fast_paths --record)")
    commit = str(reference["recorded_by"])
    assert len(commit) == 40 and all(c in "0123456789abcdef" for c in commit), commit
    ancestor = subprocess.run(["git", "-C", str(ROOT), "merge-base", "--is-ancestor", commit,
                               "HEAD"], capture_output=True)
    assert ancestor.returncode == 0, f"the fixture was recorded by {commit}, not in HEAD's history"
    print(f"fast_paths_reference.npz was recorded by commit {commit}")


def test_record_refuses_a_dirty_tree_and_names_the_commit(tmp_path):
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    git("add", "a.py")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "a")
    commit = recording_commit(tmp_path)
    assert len(commit) == 40
    (tmp_path / "a.py").write_text("x = 2\n")  # a change no commit holds
    with pytest.raises(SystemExit, match="dirty work tree"):
        recording_commit(tmp_path)


if __name__ == "__main__":
    if "--record" in sys.argv:
        record()
        print(f"wrote {FIXTURE} (recorded by {recording_commit()})")


@pytest.mark.parametrize("case", sorted(CASES))
def test_osqp_c_api_path_is_the_pybind_path(reference, case, monkeypatch):
    """The soft tick calls OSQP's C API from compiled code; through osqp's Python interface
    the same solver, settings and problem give the same q̇ bit for bit."""
    from qp_gaze.kernels import osqp_c

    assert osqp_c.available() == (True, "")
    st = _states(reference, case)
    fast, fast_status = replay(case, "qp_soft_osqp", st)
    assert _build(case, "qp_soft_osqp").controller._osqp_c is not None
    monkeypatch.setattr(osqp_c, "available", lambda: (False, "test: pybind path"))
    assert _build(case, "qp_soft_osqp").controller._osqp_c is None
    pybind, pybind_status = replay(case, "qp_soft_osqp", st)
    assert fast_status == pybind_status
    assert np.array_equal(fast, pybind)
