"""The one-minute soak: hostile random targets, nodding, noisy perception — per controller."""

from __future__ import annotations

import json

import pytest

from qp_gaze.soak import main, soak_one


@pytest.mark.parametrize("mode", ["qp", "pinv", "placo"])
def test_one_minute_soak_is_safe(mode):
    r = soak_one(mode, 60.0, seed=1)
    assert r["ticks"] == 6000
    assert r["nan"] == 0 and r["nonfinite_estimates"] == 0
    assert r["sent_beyond_limits"] == 0  # nothing sent past a limit by > 1e-9
    assert r["max_measured_overshoot_rad"] <= 1e-3  # the joints stop at their limits
    assert r["memory_growth_mb"] < 10
    assert r["lost_ticks"] > 0  # the hostile targets did make it lose the target
    if mode != "pinv":
        assert r["asked_beyond_limits"] == 0  # their solvers' raw answers respect the limits


def test_soak_cli_writes_json(tmp_path, capsys):
    out = tmp_path / "soak.json"
    assert main(["--hours", "0.002", "--modes", "qp", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert rows[0]["mode"] == "qp" and rows[0]["nan"] == 0
    assert "| qp |" in capsys.readouterr().out
    assert main(["--hours", "0"]) == 2
