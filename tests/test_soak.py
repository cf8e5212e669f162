"""The one-minute soak (placo: the episode that once overshot): hostile random targets, nodding,
noisy perception — per controller."""

from __future__ import annotations

import json

import pytest

from qp_gaze.soak import main, soak_one


# placo replays the soak's first servo overshoot past 1 mrad (seed 0, t = 155.4 s): with the
# neck pitch and roll on their stops, placo chases a noisy estimate 3.6 m away with neck yaw
# and head pitch at the rate windows' full accelerations; their coupling torque (4 N·m) pushed
# the neck-pitch servo (kp 600 N·m/rad) 1.15 mrad past its limit while it held still 2 mrad
# inside — before each joint stopped its servo deflection (the robot file's
# servo_deflection_rad) inside its limits
@pytest.mark.parametrize(("mode", "sim_s", "seed"),
                         [("qp", 60.0, 1), ("pinv", 60.0, 1), ("placo", 156.0, 0)])
def test_one_minute_soak_is_safe(mode, sim_s, seed):
    r = soak_one(mode, sim_s, seed=seed)
    assert r["ticks"] == round(sim_s * 100)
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

