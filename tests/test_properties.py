"""Property-based tests (hypothesis): config overrides and hostile target sequences."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qp_gaze.config import load_config
from qp_gaze.errors import ConfigError
from qp_gaze.loop import Loop
from qp_gaze.system import build
from tests.conftest import KINEMATIC, TASKS, make_system

NUMERIC_KEYS = [
    "tasks.gaze.kp", "tasks.gaze.weight", "tasks.nodding.kn", "tasks.nodding.amplitude_rad",
    "tasks.nodding.frequency_hz", "tasks.nodding.weight", "tasks.joint_limits.ka",
    "tasks.joint_limits.threshold", "tasks.posture.weight", "tasks.posture.gain",
    "tasks.teleop.weight", "controller.rate_hz", "controller.qp.damping",
    "controller.qp.eps_abs", "controller.qp.max_iter", "controller.pinv.damping",
    "perception.rate_hz", "perception.pixel_noise_px", "perception.hold_s", "sim.physics_hz",
    "run.duration_s", "run.settle_s", "run.seed", "scenario.dwell_s",
]
values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-10**12, max_value=10**12),
    st.sampled_from(["fast", "", "1e3", "[1, 2]", "{a: 1}", "null", "true", ".nan", "-.inf"]),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(NUMERIC_KEYS), value=values)
def test_any_override_either_loads_or_gives_a_config_error(key, value):
    text = repr(value) if isinstance(value, float) and math.isfinite(value) else str(value)
    if isinstance(value, float) and not math.isfinite(value):
        text = ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
    try:
        cfg = load_config(TASKS / "default.yaml", [f"{key}={text}", *KINEMATIC])
    except ConfigError as exc:
        assert exc.key and exc.message  # names where and what
        return
    # whatever loaded is finite and builds (or is refused with a ConfigError, naming the key)
    for section in ("tasks", "controller", "run", "perception", "sim"):
        dumped = getattr(cfg, section).model_dump()
        assert _all_finite(dumped)
    try:
        build(cfg)
    except ConfigError as exc:
        assert exc.key


def _all_finite(obj) -> bool:
    if isinstance(obj, dict):
        return all(_all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_all_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


coord = st.one_of(st.floats(-200, 200), st.just(float("nan")), st.just(float("inf")),
                  st.just(-float("inf")))
target = st.tuples(coord, coord, coord)
SYSTEMS = {}


def _system(mode, priority):
    key = (mode, priority)
    if key not in SYSTEMS:
        SYSTEMS[key] = make_system(TASKS / "joint_limits.yaml", [
            *KINEMATIC, f"controller.qp.priority={priority}", "tasks.nodding.mode=secondary"],
            mode)
    return SYSTEMS[key]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mode=st.sampled_from(["qp", "pinv", "placo"]),
       priority=st.sampled_from(["soft", "strict"]),
       targets=st.lists(target, min_size=1, max_size=40),
       seed=st.integers(0, 2**31 - 1))
def test_any_target_sequence_keeps_the_head_safe(mode, priority, targets, seed):
    """Through the real loop (perception, safety layer, sim): whatever the targets, every
    command is finite and lands inside the limits; qp and placo never even ask past them."""
    s = _system(mode, priority)
    m = s.model
    loop = Loop(s)
    loop.q = m.random_configuration(np.random.default_rng(seed))
    s.sim.reset(loop.q[: m.n_joints])
    s.scenario.kind = "static"
    for r in targets:
        s.scenario.position_m = np.asarray(r, float)
        loop.tick()
    qdot, q = np.asarray(loop.log.qdot), np.asarray(loop.log.q)
    assert np.all(np.isfinite(qdot)) and np.all(np.isfinite(loop.q))
    assert loop.stats.sent_beyond_limits == 0
    assert np.all(loop.q >= m.lower - 1e-9) and np.all(loop.q <= m.upper + 1e-9)
    assert np.all(q >= m.lower - 1e-9) and np.all(q <= m.upper + 1e-9)
    if mode != "pinv":  # qp and placo respect the bounds themselves
        assert loop.stats.limit_violations == 0
