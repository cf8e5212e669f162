"""``qp-gaze run`` end to end: the files it writes and what they say."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from qp_gaze.cli import main
from tests.conftest import KINEMATIC, TASKS

FAST = [x for kv in KINEMATIC for x in ('--set', kv)]


def _run(tmp_path, name, *args):
    out = tmp_path / name
    assert main(["run", *args, "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_run_writes_the_log_and_summary(tmp_path):
    out, summary = _run(tmp_path, "qp", str(TASKS / "nodding.yaml"), *FAST, "--set",
                        "run.duration_s=3")
    with (out / "log.csv").open() as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:4] == ["t", "target_x", "target_y", "target_z"]
    for j in ("neck_pitch", "right_eye_pan", "left_virtual", "right_virtual"):
        assert f"q.{j}" in header and f"qd.{j}" in header
    for cam in ("left_narrow", "right_narrow", "left_wide", "right_wide"):
        assert f"u.{cam}" in header and f"v.{cam}" in header
    assert len(rows) == 1 + 300
    for key in ("pixel_error", "min_limit_margin_rad", "limit_violations", "solver_failures",
                "tick_us"):
        assert key in summary
    assert set(summary["pixel_error"]) == {"left_narrow", "right_narrow", "left_wide",
                                           "right_wide"}
    assert summary["tick_us"]["p99"] >= summary["tick_us"]["median"] > 0
    assert not list(out.glob(".*.tmp"))


def test_nodding_summaries_show_the_difference(tmp_path):
    """Nodding as a secondary task keeps the narrow images centred; as a disturbance it
    does not — in qp and in pinv (paper III-B)."""
    short = [*FAST, "--set", "run.duration_s=4"]
    err = {}
    for mode in ("qp", "pinv"):
        for nod in ("secondary", "disturbance"):
            _, s = _run(tmp_path, f"{mode}_{nod}", str(TASKS / "nodding.yaml"), "--mode", mode,
                        "--set", f"tasks.nodding.mode={nod}", *short)
            err[mode, nod] = s["pixel_error"]["left_narrow"]["max_px"]
            assert s["mode"] == mode and s["nodding"] == nod
    for mode in ("qp", "pinv"):
        assert err[mode, "secondary"] < 1.0
        assert err[mode, "disturbance"] > 10 * err[mode, "secondary"]


def test_joint_limit_experiment_qp_holds_the_limit_pinv_does_not(tmp_path):
    base = [str(TASKS / "joint_limits.yaml"), *FAST, "--set", "run.duration_s=8"]
    _, qp = _run(tmp_path, "qp", *base, "--mode", "qp")
    _, pinv = _run(tmp_path, "pinv", *base, "--mode", "pinv", "--set",
                   "tasks.joint_limits.enabled=false")
    assert qp["limit_violations"] == 0 and qp["min_limit_margin_rad"] >= 0
    assert pinv["limit_violations"] > 0 and pinv["min_limit_margin_joint"] == "head_pitch"
    assert qp["pixel_error"]["left_narrow"]["max_px"] < 1.0


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
def test_short_mujoco_run_centres_a_static_target(tmp_path, mode):
    _, s = _run(tmp_path, mode, str(TASKS / "default.yaml"), "--sim", "mujoco", "--mode", mode,
                "--set", "run.duration_s=3")
    assert s["sim"] == "mujoco"
    for cam in ("left_narrow", "right_narrow"):
        assert s["pixel_error"][cam]["max_px"] < 0.5
    assert np.isfinite(s["min_limit_margin_rad"])
