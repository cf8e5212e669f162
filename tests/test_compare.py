"""``qp-gaze compare --quick``: the report, its figures and its numbers."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from qp_gaze.cli import main


def test_where_the_vor_stops_helping_is_interpolated():
    from qp_gaze.compare import vor_stops_helping_ms

    assert vor_stops_helping_ms([0, 100, 200], [1.0, 100.0, 200.0], 150.0) == 150.0
    assert vor_stops_helping_ms([0, 100], [1.0, 100.0], 150.0) is None
    assert vor_stops_helping_ms([0, 100], [160.0, 200.0], 150.0) == 0.0


def test_quick_compare_writes_a_report_whose_figures_exist_and_numbers_parse(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "--quick", "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    for section in ("Distance sweep", "Nodding", "Joint limits", "Far targets",
                    "Saccades and eye–head coordination", "Model errors", "Calibration",
                    "A head on a moving body (IMU, VOR, stabilisation)"):
        assert f"## {section}" in report
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(figures) >= 6
    for f in figures:
        png = out / f
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["quick"] is True
    # the paper's table is there, side by side with ours
    assert "| 30 | 246, 317 |" in report
    # every run's numbers parse and say what the experiments claim
    nod = summary["nodding"]
    dist = nod["qp, disturbance"]["pixel_error"]["left_narrow"]["max_px"]
    sec = nod["qp, strict secondary"]["pixel_error"]["left_narrow"]["max_px"]
    assert np.isfinite(dist) and np.isfinite(sec) and dist > 10 * sec
    jl = summary["joint_limits"]
    assert jl["qp, hard limits"]["limit_violations"] == 0
    assert jl["pinv, no limit handling"]["limit_violations"] > 0
    for case in summary["distance_sweep"].values():
        assert len(case["segments"]) == 5
    sacs = summary["saccades"]["qp"]["saccades"]
    assert [round(s["amplitude_deg"] / 5) * 5 for s in sacs if s["amplitude_deg"] > 1] == [
        5, 10, 20, 40]
    stats = summary["model_errors"]["stats"]
    assert all(np.isfinite(s["median_px"]) for d in stats.values() for s in d.values())
    assert all(set(d) == {"wide stereo (projected)", "true position", "foveal (projected)"}
               for d in stats.values())
    # far targets: centred in every mode, however far
    far = summary["far_targets_worst_narrow_px"]
    assert len(far["targets_m"]) == 8
    for label in ("qp", "qp strict", "pinv", "placo", "qp, projected perception", "qp, MuJoCo"):
        assert max(far[label]) <= 0.1, (label, far[label])
    assert "Δ = right − left pan zero" in report
    # the moving base: the VOR against the visual loop alone, per case narrow error and slip
    walk = {k: v["pixel_error"]["left_narrow"] for k, v in summary["moving_base_walking"].items()}
    assert walk["visual loop alone"]["max_px"] > 20 * walk["VOR"]["max_px"]
    assert walk["VOR"]["slip_rms_px_s"] < 10.0
    assert walk["stabilised, IMU alone"]["max_px"] < 3.0
    yaw = summary["moving_base_yaw"]
    assert (yaw["VOR, latency 20 ms compensated"]["pixel_error"]["left_narrow"]["max_px"]
            < yaw["VOR, latency 20 ms"]["pixel_error"]["left_narrow"]["max_px"])
    assert 150 < summary["moving_base_vor_stops_helping_ms"]["raw"] < 200
    # the calibration study's short version: one head, before and after its own calibration
    (head,) = summary["calibration"]["heads"]
    px = head["narrow_max_px"]
    assert px["uncalibrated"] > 20, px  # the study's errors are large uncalibrated …
    assert px["calibrated"] < 0.5 * px["uncalibrated"], px  # … and calibration removes most
    assert px["calibrated"] < px["perfect"] + 1.0, px  # as good as knowing the true errors
    assert px["rendered calibrated"] < 0.5 * px["rendered uncalibrated"], px
    assert head["calibration"]["rms_px"] < 0.15
    assert (out / "calibrations" / "head_000" / "calibration.yaml").is_file()


@pytest.mark.parametrize(("args", "needle"), [
    (["--only", "nodding", "telepathy"], "--only: unknown experiment 'telepathy'"),
    (["--only", "calibration", "--heads", "0"], "--heads: must be 1 or more"),
    (["--only", "calibration", "--heads", "2", "--rendered-heads", "3"],
     "--rendered-heads: must be 0 to --heads (2)"),
])
def test_bad_compare_options_fail_clearly_and_write_nothing(tmp_path, capsys, args, needle):
    out = tmp_path / "cmp"
    assert main(["compare", *args, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()
