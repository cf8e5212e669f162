"""Shared fixtures: the two shipped heads, built the way users build them (from task files)."""

from __future__ import annotations

import os
from pathlib import Path

# Headless MuJoCo rendering must be chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from qp_gaze.config import load_config
from qp_gaze.system import build, build_model

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
# The paper's experiment files run the MuJoCo closed loop with rendered perception; tests that
# only need the control behaviour run them kinematically with the true target.
KINEMATIC = ("sim.kind=kinematic", "perception.mode=truth")
HEADS = {"foveated_head": TASKS / "default.yaml", "pan_tilt": TASKS / "pan_tilt.yaml"}


@pytest.fixture(params=sorted(HEADS))
def head_cfg(request):
    """The task file of each shipped head (foveated 7-DOF, pan–tilt 2-DOF)."""
    return load_config(HEADS[request.param])


@pytest.fixture(params=sorted(HEADS))
def head_model(request):
    return build_model(load_config(HEADS[request.param]))


@pytest.fixture
def default_cfg():
    return load_config(TASKS / "default.yaml")


def make_system(path: Path | str = TASKS / "default.yaml", overrides=(), mode=None):
    return build(load_config(path, list(overrides)), mode=mode)
