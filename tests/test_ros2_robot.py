"""``qp-gaze robot`` against real processes: bad commands rejected and counted, a second
controller refused, a killed controller answered by the watchdog.

One robot serves the whole module (its start costs seconds); the scenario runs once in the
``served`` fixture and each test checks one behaviour in what it recorded:

1. the test process sends bad commands (the robot is idle): each is rejected by reason;
2. a controller (``qp-gaze run --robot ros2``) starts and commands the robot;
3. a second controller starts: it refuses to start (exit code 3, one line);
4. the test process sends good commands while the first controller is in command: the robot
   refuses them, the controller reports a second controller;
5. the first controller is killed (SIGKILL): the robot holds.
"""

import csv
import json
import math
import os
import signal
import time

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.ros2 import msgs, topics
from qp_gaze.system import build_model
from tests.ros2_env import DOMAIN, Proc, stop_all, wait_until

TASKS = "tasks/nodding.yaml"
FAST = ["--set", "perception.mode=truth", "--set", "ros2.robot.images=false"]
CFG = load_config(TASKS)
NAMES = build_model(CFG).joint_names
WATCHDOG_S = CFG.ros2.robot.watchdog_s
PHYSICS_STEP_S = 1.0 / CFG.sim.physics_hz


def command(names=NAMES, velocities=None, positions=(), points=1):
    v = [0.0] * len(names) if velocities is None else list(velocities)
    pt = msgs.JointTrajectoryPoint(positions=list(positions), velocities=v)
    return msgs.JointTrajectory(msgs.Header(), list(names), [pt] * points)


BAD = {
    "joint_names": command(names=[*NAMES[:-1], "elbow"]),
    "length": command(velocities=[0.0] * (len(NAMES) - 1)),
    "not_finite": command(velocities=[0.0, math.nan] + [0.0] * (len(NAMES) - 2)),
    "velocity_limit": command(velocities=[100.0] + [0.0] * (len(NAMES) - 1)),
    "points": command(points=2),
}


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot")
    robot = first = second = None
    node = topics.Node(DOMAIN)
    rec = {}
    try:
        robot = Proc("robot", TASKS, *FAST, "--out", str(out))
        # the controllers import while the robot starts (each waits for its go)
        first = Proc("run", TASKS, "--robot", "ros2", *FAST, "--set", "run.duration_s=600",
                     "--out", str(out / "first"), on_go=True)
        second = Proc("run", TASKS, "--robot", "ros2", *FAST, "--out", str(out / "second"),
                      on_go=True)
        robot.wait_for("serving")
        # keep 10: every command reaches the robot, also one written before the robot's
        # reader has matched this writer (a keep-1 writer would have replaced it by then)
        writer = node.writer(CFG.ros2.command_topic, msgs.JointTrajectory, topics.RELIABLE)
        wait_until(lambda: writer.get_matched_subscriptions(), 60, "the robot's command reader")
        time.sleep(0.5)  # and the robot's reader has matched the writer
        for msg in BAD.values():  # 1. bad commands while idle
            writer.write(msg)
            time.sleep(0.05)
        robot.wait_for(r"command rejected \(points\)")
        first.go()
        robot.wait_for(r": commanded$")  # 2. the first controller commands
        second.go()
        rec["second_code"] = second.wait()  # 3. the second refuses to start
        rec["second_text"] = second.text()
        good = command(velocities=[0.01] * len(NAMES))
        for _ in range(25):  # 4. a rogue writer while the first is in command
            writer.write(good)
            time.sleep(0.02)
        rec["refused_line"] = robot.wait_for("second controller refused")[1]
        rec["detected_line"] = first.wait_for("second controller detected")[1]
        time.sleep(0.6)  # longer than takeover_s: the rogue is silent again
        killed = time.time()
        os.kill(first.pid, signal.SIGKILL)  # 5. kill -9 the controller
        first.wait(30)
        robot.wait_for("hold: watchdog", 60, after=killed)
        # the line is printed at the physics step that holds; the log's next row comes at
        # the next control tick: let the robot hold a while (real-time paced) before Ctrl-C,
        # so that the log shows what it did after the hold (a race seen once: no row after)
        time.sleep(0.5)
        robot.p.send_signal(signal.SIGINT)
        rec["robot_code"] = robot.wait()
        rec["robot_text"] = robot.text()
    finally:
        node.close()
        stop_all(robot, first, second)
    rec["summary"] = json.loads((out / "summary.json").read_text())
    with open(out / "log.csv") as f:
        rec["log"] = list(csv.DictReader(f))
    return rec


def test_robot_exits_cleanly_and_writes_its_side(served):
    assert served["robot_code"] == 0, served["robot_text"]
    s = served["summary"]
    assert s["side"] == "robot" and s["robot"]["domain"] == DOMAIN
    assert s["robot"]["commands"]["accepted"] > 0
    assert s["robot"]["joint_states_published"] > 0


def test_bad_commands_are_rejected_counted_and_never_applied(served):
    rejected = served["summary"]["robot"]["commands"]["rejected"]
    for reason in BAD:
        assert rejected[reason] == 1, (reason, rejected)
    log = served["log"]
    idle = [row for row in log if row["perception"] == "waiting"]
    assert idle, "the robot was idle while the bad commands came"
    q = np.array([[float(row[f"q.{j}"]) for j in NAMES] for row in idle])
    qd = np.array([[float(row[f"qd.{j}"]) for j in NAMES] for row in idle])
    assert np.all(qd == 0.0)  # nothing of them reached the servos
    assert np.ptp(q, axis=0).max() < 1e-6  # the head did not move


def test_a_second_controller_refuses_to_start(served):
    assert served["second_code"] == 3, served["second_text"]
    errors = [ln for ln in served["second_text"].splitlines() if ln.startswith("qp-gaze: error")]
    assert len(errors) == 1, served["second_text"]
    assert "another controller is commanding" in errors[0]
    assert "refusing to start" in errors[0]


def test_a_rogue_writer_is_refused_by_the_robot_and_reported_by_the_controller(served):
    assert served["summary"]["robot"]["commands"]["rejected"]["second_controller"] > 0
    assert "is in command" in served["refused_line"]
    assert "second controller detected" in served["detected_line"]
    writers = served["summary"]["robot"]["controllers"]
    assert sum(w["refused"] for w in writers) > 0
    # never mixed: command passes from one writer to another only after the one in command
    # was silent for takeover_s (on a loaded machine a stalled controller can be)
    for change in served["summary"]["robot"]["owner_changes"]:
        assert change["silent_s"] >= CFG.ros2.robot.takeover_s - 1e-9, change


def test_killed_controller_robot_holds_within_the_watchdog(served):
    events = served["summary"]["robot"]["watchdog"]["events"]
    assert events, served["robot_text"]
    last = events[-1]
    # in the robot's own (sim) time: the first physics step past watchdog_s without a command
    assert WATCHDOG_S - 1e-9 <= last["since_command_s"] <= WATCHDOG_S + PHYSICS_STEP_S + 1e-9
    assert f"t = {last['t_s']:.3f} s: hold: watchdog" in served["robot_text"]
    after = [row for row in served["log"] if float(row["t"]) >= last["t_s"] - 1e-9]
    assert after and all(row["perception"] == "hold" for row in after)
    assert all(float(row[f"qd.{j}"]) == 0.0 for row in after for j in NAMES)
