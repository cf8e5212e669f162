"""``qp-gaze calibrate`` end to end: one perturbed simulated head calibrated from its renders
(the truth checks), the same images read back with ``--images`` (the real-image path), and
bad input — a bad image folder, too few views, bad options — failing with one line, exit 2,
nothing written."""

from __future__ import annotations

import json
import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from qp_gaze.calibration.apply import Calibration
from qp_gaze.cli import main
from tests.conftest import TASKS

ERRORS = ["model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
          "model_errors.camera_mount_deg=1", "model_errors.focal_pct=2",
          "model_errors.principal_px=5", "model_errors.seed=2"]
POSES = "12"


def _sets(overrides):
    return [a for o in overrides for a in ("--set", o)]


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    root = tmp_path_factory.mktemp("calibrate")
    out, images = root / "out", root / "images"
    code = main(["calibrate", str(TASKS / "default.yaml"), *_sets(ERRORS), "--poses", POSES,
                 "--out", str(out), "--save-images", str(images), "--quiet"])
    assert code == 0
    return out, images, json.loads((out / "summary.json").read_text())


def test_simulated_head_is_calibrated_within_tolerance(calibrated):
    """12 views per stage and eye (the default 20 does better; see the README): the issue's
    targets, the principal points well inside theirs (0.5 px): within 0.3 px, narrow cameras
    too (0.04–0.14 px; 0.56–0.67 px when the alignment's template was not shaded like the lit
    board, calibration/align.py)."""
    out, _, s = calibrated
    assert (out / "calibration.yaml").is_file() and (out / "report.md").is_file()
    assert (out / "figures" / "corners.png").is_file()
    Calibration.load(out / "calibration.yaml")  # a valid file
    for cam, d in s["cameras"].items():
        assert d["reprojection_rms_px"] < 0.05, cam
        assert d["views_aligned"] >= 0.9 * d["views_used"], cam  # the board aligned (ECC)
    t = s["truth"]
    for cam, d in t["intrinsics"].items():
        e = d["calibrated"]
        assert abs(e["fx_pct"]) < 0.1 and abs(e["fy_pct"]) < 0.1, cam
        assert abs(e["cx_px"]) < 0.3 and abs(e["cy_px"]) < 0.3, cam
        assert abs(d["nominal"]["fx_pct"]) > 0.1  # there was something to calibrate
    for eye, d in t["wide_narrow"].items():
        assert d["calibrated"]["rotation_deg"] < 0.05, eye
        assert d["calibrated"]["across_mm"] < 0.2 and d["calibrated"]["along_mm"] < 1.0, eye
        mapping = t["mapping"][eye]["calibrated"].values()
        assert max(v["max_px"] for v in mapping) < 0.5, eye  # 0.3 m – ∞, the whole image
        assert max(v["centre_px"] for v in mapping) < 0.2, eye
    for pair, d in t["relative_poses"].items():
        assert d["calibrated"]["rotation_max_deg"] < 0.05, pair
        assert d["calibrated"]["rotation_max_deg"] < 0.2 * d["nominal"]["rotation_max_deg"], pair
    identified = [k for k, v in t["parameters"].items() if k.startswith("zero:")
                  and v["identified"]]
    assert identified
    for k in identified:
        assert abs(np.degrees(t["parameters"][k]["error"])) < 0.05, k


def test_the_same_images_read_from_a_folder_give_the_same_calibration(calibrated, tmp_path):
    """The same calibration to within what searching the whole image instead of where the
    plan expected the board changes (≈ 0.01 px a corner: 0.1 px of a 22° camera's principal
    point)."""
    out, images, _ = calibrated
    again = tmp_path / "again"
    assert main(["calibrate", str(TASKS / "default.yaml"), "--images", str(images),
                 "--out", str(again), "--quiet"]) == 0
    a = Calibration.load(out / "calibration.yaml")
    b = Calibration.load(again / "calibration.yaml")
    for cam, k in a.cameras.items():
        assert abs(b.cameras[cam].fx / k.fx - 1) < 3e-4, cam
        assert abs(b.cameras[cam].cx - k.cx) < 0.25 and abs(b.cameras[cam].cy - k.cy) < 0.25
    for j, z in a.zero.items():
        assert abs(np.degrees(b.zero[j] - z)) < 0.01, j
    summary = json.loads((again / "summary.json").read_text())
    assert "truth" not in summary and summary["images"] == str(images)


def _fails(capsys, args, *needles):
    code = main([*args, "--quiet"])  # no progress lines: the error is all there is
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("qp-gaze: error: "), err
    for n in needles:
        assert n in err[0], err[0]


def test_bad_image_folders_fail_clearly_and_write_nothing(calibrated, tmp_path, capsys):
    _, images, _ = calibrated
    out = tmp_path / "out"
    task = str(TASKS / "default.yaml")
    _fails(capsys, ["calibrate", task, "--images", str(tmp_path / "nope"), "--out", str(out)],
           "nope", "no such folder")
    (tmp_path / "empty").mkdir()
    _fails(capsys, ["calibrate", task, "--images", str(tmp_path / "empty"), "--out", str(out)],
           "has neither board/ nor head/")
    misnamed = tmp_path / "misnamed"
    shutil.copytree(images, misnamed)
    shutil.copy(images / "board" / "000_left_wide.png", misnamed / "board" / "000_cam9.png")
    _fails(capsys, ["calibrate", task, "--images", str(misnamed), "--out", str(out)],
           "000_cam9.png", "not named NNN_<camera>")
    nojoints = tmp_path / "nojoints"
    shutil.copytree(images, nojoints)
    (nojoints / "head" / "joints.csv").unlink()
    _fails(capsys, ["calibrate", task, "--images", str(nojoints), "--out", str(out)],
           "joints.csv", "missing")
    few = tmp_path / "few"
    (few / "board").mkdir(parents=True)
    for p in sorted((images / "board").glob("00[0-3]_*.png")):
        shutil.copy(p, few / "board" / p.name)
    _fails(capsys, ["calibrate", task, "--images", str(few), "--out", str(out)],
           "usable board views", "at least 6")
    assert not out.exists()


def test_bad_options_fail_clearly(tmp_path, capsys):
    out = tmp_path / "out"
    task = str(TASKS / "default.yaml")
    _fails(capsys, ["calibrate", task, "--poses", "3", "--out", str(out)], "--poses",
           "at least 6")
    _fails(capsys, ["calibrate", task, "--set", "model_errors.focal_pct=-1", "--out",
                    str(out)], "model_errors.focal_pct")
    assert not out.exists()
    a_file = tmp_path / "a_file"
    a_file.write_text("mine\n")
    _fails(capsys, ["calibrate", task, "--out", str(a_file)], "--out", "is a file")
    assert a_file.read_text() == "mine\n"
