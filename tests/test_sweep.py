"""``qp-gaze sweep`` end to end: rows, failures, resuming after a kill, a Dask cluster."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from qp_gaze.cli import main
from qp_gaze.sweep.results import read_csv
from tests.conftest import ROOT

# The sweep file of the issue, as written (its base is relative to the file).
ISSUE = """\
base: ../tasks/default.yaml          # relative to the sweep file
set: [sim.kind=kinematic, perception.mode=truth, run.duration_s=3]
grid:
  tasks.gaze.kp: [5.0, 10.0]
  scenario.position_m: [[1.0, 0.15, 1.5], [1.5, -0.3, 1.7]]
  run.seed: [0, 1]
metrics: [pixel_error.left_narrow.max_px, gaze_error_m.max]
"""
AXES = ["tasks.gaze.kp", "scenario.position_m", "run.seed"]
METRICS = ["pixel_error.left_narrow.max_px", "gaze_error_m.max"]
SAME = [*AXES, *METRICS, "status", "error", "run"]  # every column but the wall time


def _issue_sweep(tmp_path):
    (tmp_path / "tasks").symlink_to(ROOT / "tasks")
    (tmp_path / "sweeps").mkdir()
    path = tmp_path / "sweeps" / "SWEEP.yaml"
    path.write_text(ISSUE)
    return path


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The issue's sweep on two local worker processes."""
    tmp = tmp_path_factory.mktemp("sweep")
    path = _issue_sweep(tmp)
    out = tmp / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    return path, out, read_csv(out / "results.csv")


def test_the_issue_sweep_gives_eight_rows_with_the_right_overrides(local_run):
    path, out, rows = local_run
    assert len(rows) == 8
    assert list(rows[0]) == [*AXES, *METRICS, "status", "error", "wall_s", "run"]
    combos = {(r["tasks.gaze.kp"], r["scenario.position_m"], r["run.seed"]) for r in rows}
    assert combos == {(kp, pos, seed) for kp in ("5.0", "10.0")
                      for pos in ("[1.0, 0.15, 1.5]", "[1.5, -0.3, 1.7]") for seed in "01"}
    for r in rows:
        assert r["status"] == "ok" and r["error"] == "" and float(r["wall_s"]) > 0
        summary = json.loads((out / "runs" / r["run"] / "summary.json").read_text())
        assert summary["overrides"] == [
            "sim.kind=kinematic", "perception.mode=truth", "run.duration_s=3",
            f"tasks.gaze.kp={r['tasks.gaze.kp']}",
            f"scenario.position_m={r['scenario.position_m']}", f"run.seed={r['run.seed']}"]
        assert summary["sim"] == "kinematic" and summary["ticks"] == 300
        assert summary["tasks"] == str((path.parent / "../tasks/default.yaml").resolve())
        assert float(r[METRICS[0]]) == summary["pixel_error"]["left_narrow"]["max_px"]
        assert float(r[METRICS[1]]) == summary["gaze_error_m"]["max"]
    # the gain does what a gain does: the slower one leaves a larger error after 2 s
    err = {(r["tasks.gaze.kp"], r["scenario.position_m"]): float(r[METRICS[0]]) for r in rows}
    for pos in ("[1.0, 0.15, 1.5]", "[1.5, -0.3, 1.7]"):
        assert err["5.0", pos] > 5 * err["10.0", pos]
    report = (out / "report.md").read_text()
    for key in AXES:
        assert f"## Against `{key}`" in report
        assert (out / "figures" / f"{key}.png").read_bytes()[:4] == b"\x89PNG"
    assert not list(out.rglob(".*.tmp"))


def test_a_sweep_run_again_runs_nothing(local_run, capsys):
    path, out, rows = local_run
    before = {r["run"]: (out / "runs" / r["run"] / "point.json").read_text() for r in rows}
    assert main(["sweep", str(path), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert "(8 done before, 0 to run)" in capsys.readouterr().err
    assert before == {r: (out / "runs" / r / "point.json").read_text() for r in before}


def test_a_dask_cluster_gives_the_same_rows(local_run, tmp_path, monkeypatch, capsys):
    """A LocalCluster started here; the sweep pointed at its scheduler by
    $DASK_SCHEDULER_ADDRESS (what --address does)."""
    from distributed import LocalCluster

    path, _, rows = local_run
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      scheduler_port=0, dashboard_address=None) as cluster:
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
        out = tmp_path / "dask"
        assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 0
        assert f"on Dask cluster at {cluster.scheduler_address} (2 threads)" in \
            capsys.readouterr().err
    dask_rows = read_csv(out / "results.csv")
    assert [{k: r[k] for k in SAME} for r in dask_rows] == [{k: r[k] for k in SAME}
                                                            for r in rows]
    workers = {json.loads((out / "runs" / r["run"] / "point.json").read_text())["worker"]
               for r in dask_rows}
    assert os.getpid() not in {int(w.split(":")[1]) for w in workers}


def test_failing_points_are_recorded_and_the_rest_finish(tmp_path, capsys):
    """An error (a joint the robot does not have: found at build time, on the worker) and a
    timeout; the good point finishes, and the command says some failed (exit 1). The timeout
    leaves the good run (≈ 0.6 s of CPU) room for a 25-fold slowdown on a loaded machine."""
    path = tmp_path / "fail.yaml"
    path.write_text(f"""\
base: {ROOT / 'tasks' / 'default.yaml'}
set: [sim.kind=kinematic, perception.mode=truth, run.settle_s=0.5]
grid:
  sim.initial: [{{}}, {{no_such_joint: 0.1}}]
  run.duration_s: [1.0, 20000.0]
metrics: [gaze_error_m.max]
timeout_s: 15
""")
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    rows = {(r["sim.initial"], r["run.duration_s"]): r for r in read_csv(out / "results.csv")}
    good = rows["{}", "1.0"]
    assert good["status"] == "ok" and float(good["gaze_error_m.max"]) >= 0
    slow = rows["{}", "20000.0"]
    assert slow["status"] == "timeout" and "15 s" in slow["error"]
    assert 14 < float(slow["wall_s"]) < 90
    for dur in ("1.0", "20000.0"):
        bad = rows["{no_such_joint: 0.1}", dur]
        assert bad["status"] == "error" and bad["gaze_error_m.max"] == ""
        assert bad["error"].startswith("ConfigError: ") and "no_such_joint" in bad["error"]
        assert "unknown joint" in (out / "runs" / bad["run"] / "error.txt").read_text()
    assert "3 failed" in capsys.readouterr().out
    assert "## Failed runs" in (out / "report.md").read_text()


def _wait_for_runs(out, n, proc, limit_s=300):
    t0 = time.monotonic()
    while len(list((out / "runs").glob("*/point.json"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < limit_s
        time.sleep(0.05)
    return {p.parent.name: p.read_text() for p in (out / "runs").glob("*/point.json")}


def test_an_interrupted_sweep_resumes_without_running_finished_points_again(tmp_path, capsys):
    """Ctrl-C (SIGINT), then a hard kill (SIGKILL) of real `qp-gaze sweep` processes mid-run;
    then the same command finishes the rest and runs no finished point again."""
    path = tmp_path / "long.yaml"
    path.write_text(f"""\
base: {ROOT / 'tasks' / 'default.yaml'}
set: [sim.kind=kinematic, perception.mode=truth, run.duration_s=5]
grid:
  tasks.gaze.kp: [4.0, 6.0, 8.0, 10.0, 12.0, 14.0]
metrics: [gaze_error_m.max]
""")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "qp_gaze.cli", "sweep", str(path), "--out", str(out),
           "--workers", "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    done1 = _wait_for_runs(out, 1, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "run the same command again" in err
    rows = read_csv(out / "results.csv")  # written on the way out: finished and pending
    assert len(rows) == 6 and {r["status"] for r in rows} <= {"ok", "pending"}
    finished = {r["run"] for r in rows if r["status"] == "ok"}
    assert finished and finished <= set(done1) | set(_done(out))
    assert len(finished) < 6

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    done2 = _wait_for_runs(out, len(finished) + 1, proc)
    proc.kill()  # no clean-up at all
    proc.communicate()
    before = _done(out)  # a kill may leave a temporary file, never a half-written run:
    for key in before:
        json.loads((out / "runs" / key / "summary.json").read_text())
    assert set(done2) <= set(before) and 0 < len(before) < 6

    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert f"({len(before)} done before, {6 - len(before)} to run)" in capsys.readouterr().err
    after = _done(out)
    assert len(after) == 6
    assert {k: after[k] for k in before} == before  # not run again
    assert [r["status"] for r in read_csv(out / "results.csv")] == ["ok"] * 6


def _done(out):
    return {p.parent.name: p.read_text() for p in (out / "runs").glob("*/point.json")
            if json.loads(p.read_text())["status"] == "ok"}
