"""The open task set: tasks defined outside qp_gaze/tasks/ through the public API act in every
controller; the compiled tick and the numpy path give the same problem for every row shape;
YAML instances of a kind start from the kind's defaults; bad entries get one clear line."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from numba import njit

from qp_gaze.config import load_config
from qp_gaze.controllers.qp import GazeSplit, _normal_equations
from qp_gaze.errors import ConfigError
from qp_gaze.loop import Loop
from qp_gaze.system import build
from qp_gaze.tasks import (
    TASK_KINDS,
    BoundsTask,
    FeedForwardTask,
    JointTask,
    Param,
    PointTask,
    RowsTask,
    TaskRows,
    TaskSet,
    TaskSettings,
    TickState,
    selection,
)
from qp_gaze.tasks.base import S_RDOT, S_T, joint_index
from tests.conftest import KINEMATIC, TASKS

# ----------------------------------------------------------------------- tasks of this file


class SwaySettings(TaskSettings):
    weight: float
    joint: str
    amplitude_rad_s: float


@njit(cache=True)
def sway_law(q, s, F, p, cf, ci, rows, b):
    """q̇_joint = A·cos(t): one row; p = (weight, amplitude_rad_s)."""
    rows[0] = ci[0]
    b[0] = p[1] * np.cos(s[S_T])
    return 1


class SwayTask(JointTask):
    """A user's joint task: sway one joint at A·cos(t) [rad/s]."""

    kind = "test_sway"
    Settings = SwaySettings
    weight = Param()
    amplitude_rad_s = Param()
    params = ("weight", "amplitude_rad_s")
    law = sway_law

    def __init__(self, weight: float, joint: str, amplitude_rad_s: float) -> None:
        self.weight = weight
        self.joint = joint
        self.amplitude_rad_s = amplitude_rad_s

    def constants(self, model):
        return np.zeros(0), np.array([joint_index(model, "joint", self.joint)])

    def max_rows(self, model):
        return 1


class PlainSwayTask(SwayTask):
    """The same law in plain Python (no compiled code): the numpy path."""

    kind = "test_sway_plain"

    def select(self, model, state):
        if self.weight <= 0:
            return None
        i = model.index(self.joint)
        return np.array([i]), np.array([self.amplitude_rad_s * np.cos(state.t)]), self.weight


class HoldFrameSettings(TaskSettings):
    weight: float
    frame: str


@njit(cache=True)
def hold_frame_law(q, s, F, p, cf, ci, rows, b):
    """The frame's origin moves at the target's velocity (3 frame-point rows)."""
    for a in range(3):
        b[a] = s[S_RDOT + a]
    return 3


class HoldFrameTask(PointTask):
    kind = "test_hold_frame"
    Settings = HoldFrameSettings
    weight = Param()
    params = ("weight",)
    law = hold_frame_law

    def __init__(self, weight: float, frame: str) -> None:
        self.weight = weight
        self.frame = frame

    def points(self, model):
        return [self.frame]


class DriftSettings(TaskSettings):
    velocity_m_s: list[float]


@njit(cache=True)
def drift_law(q, s, F, p, cf, ci, rows, b):
    """Adds a constant velocity to every gaze row (a feed-forward)."""
    for k in range(b.shape[0]):
        b[k] += p[k % 3]
    return 0


class DriftTask(FeedForwardTask):
    kind = "test_drift"
    Settings = DriftSettings
    velocity_m_s = Param(vector=True)
    params = ("velocity_m_s",)
    law = drift_law

    def __init__(self, velocity_m_s: list[float]) -> None:
        self.velocity_m_s = velocity_m_s


class BlockSettings(TaskSettings):
    joints: list[str]


@njit(cache=True)
def block_law(q, s, F, p, cf, ci, rows, b):
    """q̇ = 0 on the joints ci (hard)."""
    for j in range(ci.shape[0]):
        rows[j] = ci[j]
        b[2 * j] = 0.0
        b[2 * j + 1] = 0.0
    return ci.shape[0]


class BlockTask(BoundsTask):
    kind = "test_block"
    Settings = BlockSettings
    law = block_law

    def __init__(self, joints: list[str]) -> None:
        self.joints = list(joints)

    def constants(self, model):
        return np.zeros(0), np.array([joint_index(model, f"joints.{k}", j)
                                      for k, j in enumerate(self.joints)], dtype=np.int64)

    def max_rows(self, model):
        return len(self.joints)


class CoupleSettings(TaskSettings):
    weight: float


class CoupleTask(RowsTask):
    """General rows: the two eye pans move together (q̇_l − q̇_r = 0)."""

    kind = "test_couple"
    Settings = CoupleSettings
    weight = Param()
    params = ("weight",)

    def __init__(self, weight: float) -> None:
        self.weight = weight

    def rows(self, model, state):
        A = selection(model, [model.index("left_eye_pan")]) - \
            selection(model, [model.index("right_eye_pan")])
        return TaskRows(A, np.zeros(1), self.weight)


SWAY = "tasks.my_sway={kind: test_sway, weight: 0.5, joint: neck_yaw, amplitude_rad_s: 0.3}"


def _system(extra=(), mode="qp", path="default.yaml"):
    return build(load_config(TASKS / path, [*KINEMATIC, "tasks.posture.weight=0", *extra]),
                 mode=mode)


_CONVERGED: list[np.ndarray] = []


def _state(s, t=0.3):
    """The head after 1 s on the default file's static target (gaze converged; the virtual
    lengths then made unequal: with both tips on one point the gaze rows are singular), that
    target, a small ṙ."""
    if not _CONVERGED:
        loop = Loop(_system())
        loop.run(1.0)
        q = loop.q.copy()
        q[loop.s.model.n_joints:] *= [0.8, 1.25]
        _CONVERGED.append(q)
    r = np.array(load_config(TASKS / "default.yaml").scenario.position_m)
    return _CONVERGED[0].copy(), r, np.array([0.05, -0.02, 0.01]), t


def _strong(ctrl, J, err):
    """The gaze residual ``err`` on the strong directions of J (the ones strict priority imposes
    exactly): the converged state's weak one (σ = 0.015, the tips' vertical disparity) strict
    priority weighs like the gaze task (qp_gaze.controllers.qp.GazeSplit)."""
    split = GazeSplit.of(J, ctrl.W)
    assert split.weak.shape[0] == 1
    return err - split.weak.T @ (split.weak @ err)


def _numpy_problem(s, q, r, rdot, t):
    """The soft QP from the numpy path: primary rows (feed-forwards in), secondary rows."""
    c, m = s.controller, s.model
    m.update(q)
    st = TickState(q, r, rdot, t)
    gaze = s.tasks.primary_rows(m, st)
    H, g = _normal_equations([gaze, *s.tasks.secondary_rows(m, st)], m.nq)
    H += c.damping * np.diag(c.W)
    lb, ub = c.velocity_bounds(q)
    s.tasks.limit(m, st, lb, ub)
    return H, g, lb, ub, gaze.b


# ----------------------------------------------------------------------- the tests


def test_tasks_of_this_file_are_registered_by_kind():
    for kind, cls in [("test_sway", SwayTask), ("test_hold_frame", HoldFrameTask),
                      ("test_drift", DriftTask), ("test_block", BlockTask)]:
        assert TASK_KINDS[kind] is cls and cls.compiled
    assert not PlainSwayTask.compiled and not CoupleTask.compiled


@pytest.mark.parametrize("mode,priority", [("qp", "soft"), ("qp", "strict"), ("pinv", None),
                                           ("placo", None)])
def test_a_task_from_this_file_acts_in_every_controller(mode, priority):
    """The sway task asks the neck yaw for A·cos(t): with it, the neck yaw moves that way
    (in strict priority and pinv only inside the gaze task's null space)."""
    extra = [f"controller.qp.priority={priority}"] if priority else []
    extra.append("controller.pinv.scale_to_velocity_limits=false")  # J·q̇ = ẋ exactly
    with_task = _system([*extra, SWAY], mode)
    without = _system(extra, mode)
    assert isinstance(with_task.tasks.my_sway, SwayTask)
    q, r, rdot, t = _state(with_task)
    a = with_task.controller.step(q, r, rdot, t)
    b = without.controller.step(q, r, rdot, t)
    assert a.ok and b.ok
    i = with_task.model.index("neck_yaw")
    assert a.qdot[i] - b.qdot[i] > 0.02  # towards +0.3·cos(0.3) rad/s
    if mode == "pinv" or priority == "strict":  # the gaze rows are untouched
        m = with_task.model
        m.update(q)
        gaze = with_task.tasks.primary_rows(m, TickState(q, r, rdot, t))
        err = gaze.A @ a.qdot - gaze.b
        if priority == "strict":
            err = _strong(with_task.controller, gaze.A, err)
        np.testing.assert_allclose(err, 0.0, atol=1e-6)
    if mode == "qp" and priority == "soft":
        assert with_task.controller._tick is not None  # compiled, not the numpy path


def test_live_edit_of_a_task_parameter_takes_effect_in_the_compiled_tick():
    s = _system([SWAY])
    q, r, rdot, t = _state(s)
    i = s.model.index("neck_yaw")
    first = s.controller.step(q, r, rdot, t).qdot[i]
    s.tasks.my_sway.amplitude_rad_s = -0.3
    assert s.tasks.params[s.tasks.offsets["my_sway"] + 1] == -0.3  # what the kernel reads
    second = s.controller.step(q, r, rdot, t).qdot[i]
    assert second < first - 0.04
    s.tasks.my_sway.weight = 0.0  # weight 0: the task asks nothing
    off = _system().controller.step(q, r, rdot, t).qdot[i]
    assert s.controller.step(q, r, rdot, t).qdot[i] == pytest.approx(off, abs=1e-6)  # OSQP


def test_a_plain_python_task_runs_on_the_numpy_path_and_says_so(caplog):
    """The same law without compiled code: one log line, and the exact solver's q̇ of the
    compiled task."""
    plain = SWAY.replace("test_sway", "test_sway_plain")
    common = ["controller.qp.solver=daqp"]
    with caplog.at_level(logging.INFO, logger="qp_gaze"):
        numpy_path = _system([*common, plain])
    lines = [r for r in caplog.records if "numpy path" in r.getMessage()]
    assert len(lines) == 1 and "sway" in lines[0].getMessage()
    assert numpy_path.controller._tick is None
    compiled = _system([*common, SWAY])
    for k in range(5):
        q, r, rdot, _ = _state(compiled)
        t = 0.2 * k
        a = compiled.controller.step(q, r, rdot, t)
        b = numpy_path.controller.step(q, r, rdot, t)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-9)


SHAPES = {
    "joint": [SWAY],
    "point": ["tasks.hold={kind: test_hold_frame, weight: 0.2, frame: head}"],
    "feed-forward": ["tasks.drift={kind: test_drift, velocity_m_s: [0.1, -0.2, 0.05]}"],
    "bounds": ["tasks.block={kind: test_block, joints: [neck_roll, neck_yaw]}"],
    "all": [SWAY, "tasks.hold={kind: test_hold_frame, weight: 0.2, frame: head}",
            "tasks.drift={kind: test_drift, velocity_m_s: [0.1, -0.2, 0.05]}",
            "tasks.block={kind: test_block, joints: [neck_roll, neck_yaw]}",
            "tasks.nodding.mode=secondary", "tasks.joint_limits.enabled=true"],
}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_compiled_tick_and_numpy_path_build_the_same_problem(shape):
    s = _system(SHAPES[shape])
    k = s.controller._tick
    assert k is not None
    rng = np.random.default_rng(8)
    for j in range(20):
        q = s.model.random_configuration(rng, margin=0.05)
        r = np.array([1.0, 0.0, 1.6]) + rng.normal(0, 0.4, 3)
        rdot, t = rng.normal(0, 0.3, 3), 0.1 * j
        assert k.assemble(q, r, rdot, t) == 0
        H, g, lb, ub, b = _numpy_problem(s, q, r, rdot, t)
        for fast, ref in ((k.H, H), (k.g, g), (k.lb, lb), (k.ub, ub), (k.b, b)):
            np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12 * (1 + np.max(np.abs(ref))))


def test_feed_forward_reaches_the_gaze_rows_of_every_controller():
    ff = SHAPES["feed-forward"]
    for mode, extra in (("pinv", []), ("qp", ["controller.qp.priority=strict"])):
        s = _system([*ff, *extra], mode)
        q, r, rdot, t = _state(s)
        res = s.controller.step(q, r, rdot, t)
        s.model.update(q)
        st = TickState(q, r, rdot, t)
        gaze = s.tasks.primary.rows(s.model, st)  # without the feed-forward
        want = gaze.b + np.tile([0.1, -0.2, 0.05], len(s.model.eyes))
        err = gaze.A @ res.qdot - want
        np.testing.assert_allclose(err if mode == "pinv" else _strong(s.controller, gaze.A, err),
                                   0.0, atol=1e-6)


@pytest.mark.parametrize("mode,extra", [("qp", []), ("qp", ["controller.qp.solver=boxqp"]),
                                        ("qp", ["controller.qp.priority=strict"]),
                                        ("placo", [])])
def test_bounds_task_blocks_joints_hard(mode, extra):
    s = _system([*SHAPES["bounds"], *extra], mode)
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = s.model.random_configuration(rng, margin=0.2)
        r = np.array([1.0, 0.0, 1.6]) + rng.normal(0, 0.5, 3)
        res = s.controller.step(q, r, np.zeros(3), 0.0)
        # strict priority: on one of these states stage 2 stops at its iteration cap (it did
        # before the caps were counted, silently); the gaze-optimal stage-1 command it sends
        # keeps the bounds too
        assert res.ok or res.status.startswith("fallback: stage 2: "), res.status
        for j in ("neck_roll", "neck_yaw"):
            assert res.qdot[s.model.index(j)] == pytest.approx(0.0, abs=1e-7)
        assert np.max(np.abs(res.qdot)) > 1e-3  # the other joints still work


def test_pinv_refuses_bounds_and_placo_refuses_general_rows():
    """Both are the task file's errors (ConfigError: one line, exit 2), on controller.mode."""
    with pytest.raises(ConfigError, match=r"controller.mode: pinv has no hard bounds.*block"):
        _system(SHAPES["bounds"], "pinv")
    couple = ["tasks.couple={kind: test_couple, weight: 0.1}"]
    with pytest.raises(ConfigError, match=r"controller.mode: placo mode maps.*couple.*general"):
        _system(couple, "placo")
    s = _system(couple, "qp")  # qp and pinv take general rows (numpy path)
    q, r, rdot, t = _state(s)
    assert s.controller._tick is None and s.controller.step(q, r, rdot, t).ok
    assert _system(couple, "pinv").controller.step(q, r, rdot, t).ok


# ----------------------------------------------------------------------- YAML


def test_a_new_instance_of_a_kind_starts_from_the_defaults_file(tmp_path):
    p = tmp_path / "two_postures.yaml"
    p.write_text(f"base: {TASKS / 'default.yaml'}\ntasks:\n"
                 "  posture: {weight: 0.0}\n"
                 "  posture_eyes: {kind: posture, joints: [left_eye_pan, right_eye_pan], "
                 "gain: 3.0}\n")
    cfg = load_config(p, list(KINEMATIC))
    default = load_config(TASKS / "default.yaml").tasks.posture
    eyes = cfg.tasks.posture_eyes
    assert cfg.tasks.kind_of("posture_eyes") == "posture"
    assert eyes.gain == 3.0 and eyes.weight == default.weight  # not the file's posture weight 0
    s = build(cfg)
    assert list(s.tasks.__iter__())[-1].name == "posture_eyes"
    q = s.model.random_configuration(np.random.default_rng(1), margin=0.3)
    s.model.update(q)
    rows = s.tasks.posture_eyes.rows(s.model, TickState(q, np.zeros(3), np.zeros(3), 0.0))
    np.testing.assert_array_equal(rows.joints, [s.model.index("left_eye_pan"),
                                                s.model.index("right_eye_pan")])
    np.testing.assert_allclose(rows.b, 3.0 * (s.model.rest[rows.joints] - q[rows.joints]))


@pytest.mark.parametrize("entry,key,message", [
    ("foo: {weight: 1}", "tasks.foo", "unknown task 'foo': name a task kind"),
    ("extra: {kind: jump}", "tasks.extra", "unknown task kind 'jump'; known kinds: "),
    ("posture: {kind: teleop}", "tasks.posture", "must be of that kind"),
    ("look: {kind: gaze}", "tasks", "exactly one gaze task"),
    ("my_sway: {kind: test_sway, weight: 1, joint: neck_yaw}", "tasks.my_sway.amplitude_rad_s",
     "missing key"),
    ("my_sway: {kind: test_sway, weight: 1, joint: jaw, amplitude_rad_s: 0}", "tasks.my_sway.joint",
     "'jaw' is not a controlled joint"),
    ("posture_eyes: {kind: posture, joints: [neck_yaw, elbow]}", "tasks.posture_eyes.joints.1",
     "'elbow' is not a controlled joint"),
    ("posture_eyes: {kind: posture, gainn: 2}", "tasks.posture_eyes.gainn",
     "unknown key; allowed here: gain, joints, weight (and kind)"),
])
def test_bad_task_entries_get_one_clear_line(tmp_path, entry, key, message):
    p = tmp_path / "bad.yaml"
    p.write_text(f"base: {TASKS / 'default.yaml'}\ntasks:\n  {entry}\n")
    with pytest.raises(ConfigError) as exc:
        build(load_config(p, list(KINEMATIC)))
    assert exc.value.file == str(p.resolve())
    assert exc.value.key == key
    assert message in exc.value.message


def test_task_set_rules():
    s = _system()
    with pytest.raises(ValueError, match="already belongs to a task set"):
        TaskSet(list(s.tasks))
    with pytest.raises(ValueError, match="exactly one primary"):
        TaskSet([SwayTask(1.0, "neck_yaw", 0.1)])
    with pytest.raises(AttributeError, match="no task named 'nope'"):
        _ = s.tasks.nope
    with pytest.raises(ValueError, match="must be one of"):
        s.tasks.nodding.mode = "sometimes"
    with pytest.raises(ValueError, match="needs 3 finite values"):
        s.tasks.teleop.velocity_rad_s = [0.1]
    with pytest.raises(TypeError, match="compiled law or its own select"):
        type("NoLaw", (JointTask,), {"kind": "test_no_law", "Settings": BlockSettings,
                                     "__init__": lambda self, joints: None})
    with pytest.raises(TypeError, match=r"fields .* must be .*constructor keywords"):
        type("Mismatch", (JointTask,), {"kind": "test_mismatch", "Settings": BlockSettings,
                                        "law": block_law, "__init__": lambda self, j: None})
    with pytest.raises(ValueError, match="already registered"):
        type("Posture2", (JointTask,), {"kind": "posture", "Settings": BlockSettings,
                                        "law": block_law, "__init__": lambda self, joints: None})
