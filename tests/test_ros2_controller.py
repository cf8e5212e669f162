"""``qp-gaze run --robot ros2`` against real processes: the closed loop through the robot's
images, a robot that is lost and comes back, NaN and stale joint states."""

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from qp_gaze.config import load_config
from qp_gaze.experiment import run_experiment
from qp_gaze.ros2 import msgs, topics
from qp_gaze.system import build_model
from tests.ros2_env import DOMAIN, START_S, Proc, stop_all, wait_until

TASKS = "tasks/nodding.yaml"
FAST = ["--set", "perception.mode=truth", "--set", "ros2.robot.images=false"]
CFG = load_config(TASKS)
NAMES = build_model(CFG).joint_names
STALE_S = CFG.ros2.controller.stale_s
TIMEOUT_S = 8.0  # ros2.controller.robot_timeout_s: the second robot starts well within it


class Spy:
    """Records the wall time (DDS source timestamp) of every command on the command topic, and
    whether all its numbers were finite."""

    def __init__(self, node: topics.Node) -> None:
        self.reader = node.reader(CFG.ros2.command_topic, msgs.JointTrajectory, topics.RELIABLE)
        self.times: list[float] = []
        self.finite = True

    def drain(self) -> None:
        for m in topics.take(self.reader):
            self.times.append(m.sample_info.source_timestamp * 1e-9)
            for pt in m.points:
                self.finite &= all(map(math.isfinite, [*pt.positions, *pt.velocities]))

    def between(self, a: float, b: float) -> int:
        return sum(1 for t in self.times if a <= t <= b)


def test_closed_loop_through_the_robots_images(tmp_path):
    """The paper's nodding experiment, short: rendered wide stereo from the image topics."""
    robot = Proc("robot", TASKS, "--out", str(tmp_path / "robot"))
    try:
        robot.wait_for("serving")
        res = run_experiment(TASKS, ["run.duration_s=3", "run.settle_s=1"], robot="ros2",
                             out=tmp_path / "controller")
        robot.p.send_signal(signal.SIGINT)
        assert robot.wait() == 0, robot.text()
    finally:
        stop_all(robot)
    r2 = res.summary["ros2"]
    assert r2["frames_observed"] > 0 and min(r2["images_received"].values()) > 0
    assert res.summary["perception_ticks"].get("seen", 0) > 0
    assert r2["commands_sent"] > 0 and r2["joint_states_received"] > 0
    side = json.loads((tmp_path / "robot" / "summary.json").read_text())
    assert side["robot"]["commands"]["accepted"] > 0
    assert all(c["published"] > 0 for c in side["robot"]["cameras"].values())
    # the true pixels, from the robot's side, are those of a head that tracks the target
    assert side["pixel_error"]["left_narrow"]["max_px"] is not None
    assert res.summary["sent_beyond_limits"] == 0


def test_lost_robot_reported_nothing_sent_resumed_then_timeout(tmp_path):
    node = topics.Node(DOMAIN)
    spy = Spy(node)
    first = second = ctl = None
    try:
        first = Proc("robot", TASKS, *FAST)
        second = Proc("robot", TASKS, *FAST, on_go=True)  # imported, waiting
        ctl = Proc("run", TASKS, "--robot", "ros2", *FAST, "--set", "run.duration_s=600",
                   "--set", f"ros2.controller.robot_timeout_s={TIMEOUT_S}",
                   "--out", str(tmp_path), on_go=True)
        first.wait_for("serving")
        ctl.go()
        first.wait_for(": commanded$")
        wait_until(lambda: spy.drain() or len(spy.times) > 20, 60, "commands")
        killed = time.time()
        os.kill(first.pid, signal.SIGKILL)
        first.wait(30)
        ctl.wait_for("hold: no joint state", 30, after=killed)
        time.sleep(0.5)
        spy.drain()
        started = time.time()
        second.go()
        ctl.wait_for("a new robot", after=started)
        ctl.wait_for("resumed", after=started)
        wait_until(lambda: spy.drain() or spy.between(started, math.inf) > 20, 60,
                   "commands to the second robot")
        killed2 = time.time()
        os.kill(second.pid, signal.SIGKILL)
        second.wait(30)
        code = ctl.wait(60)
        spy.drain()
    finally:
        node.close()
        stop_all(first, second, ctl)
    text = ctl.text()
    assert code == 3, text
    errors = [ln for ln in text.splitlines() if ln.startswith("qp-gaze: error")]
    assert len(errors) == 1 and "robot lost: no valid /joint_states for" in errors[0], text
    assert f"robot_timeout_s = {TIMEOUT_S:g}" in errors[0]
    # it waited for the robot as long as it was told (in its own measure: no wall-clock bound
    # of the test's, which a loaded machine would break)
    waited = float(re.search(r"for (\d+\.\d) s", errors[0]).group(1))
    assert waited >= TIMEOUT_S, errors[0]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "robot lost" in summary["stopped"]
    holds = summary["ros2"]["holds"]  # (a loaded machine can add short ones of its own)
    lost = [next(h for h in holds if h["wall_s"] > killed), holds[-1]]
    assert lost[1]["wall_s"] > killed2
    assert all(h["reason"].startswith("no joint state for") for h in lost), holds
    # never before the newest joint state is stale (how soon after is a figure of
    # summary.json's ros2.holds, not asserted: a loaded machine delays any process)
    assert all(h["reported_after_s"] >= STALE_S for h in holds), holds
    # after each report, nothing was sent: until the second robot came, and never again
    assert spy.between(lost[0]["wall_s"], started) == 0
    assert spy.between(started, killed2) > 0  # resumed with the second robot
    assert spy.between(lost[1]["wall_s"], math.inf) == 0
    assert spy.finite


class FakeRobot(threading.Thread):
    """The test process as the robot: /joint_states at 100 Hz, stamped on its own clock, whose
    positions a phase schedule makes NaN (``nan``) or stops (``silent``)."""

    def __init__(self, node: topics.Node, spy: Spy) -> None:
        super().__init__(daemon=True)
        self.writer = node.writer(topics.JOINT_STATES, msgs.JointState, topics.RELIABLE)
        self.spy = spy
        self.phase = "good"
        self.running = True
        self.q = [0.0] * len(NAMES)

    def run(self) -> None:
        k, start = 0, time.monotonic()
        while self.running:
            stamp = k * 0.01
            if self.phase != "silent":
                q = list(self.q)
                if self.phase == "nan":
                    q[NAMES.index("neck_pitch")] = math.nan
                self.writer.write(msgs.JointState(msgs.header(stamp), list(NAMES), q,
                                                  [0.0] * len(q), []))
            self.spy.drain()
            k += 1
            time.sleep(max(0.0, start + k * 0.01 - time.monotonic()))


@pytest.mark.parametrize("phase", ["nan", "silent"])
def test_bad_or_stale_joint_states_make_the_controller_hold(tmp_path, phase):
    node = topics.Node(DOMAIN)
    spy = Spy(node)
    fake = FakeRobot(node, spy)
    ctl = None
    fake.start()
    try:
        ctl = Proc("run", TASKS, "--robot", "ros2", *FAST, "--set", "run.duration_s=600",
                   "--out", str(tmp_path))
        wait_until(lambda: len(spy.times) > 20, START_S, "commands")  # a start
        t0 = time.time()
        fake.phase = phase
        time.sleep(0.4)
        t1 = time.time()
        fake.phase = "good"
        wait_until(lambda: spy.between(t1, math.inf) > 20, 60, "commands after the fault")
        reason = "joint state not finite" if phase == "nan" else "no joint state for"
        held, hold = ctl.wait_for(f"hold: {reason}", 10, after=t0)
        resumed = ctl.wait_for(f"resumed after .* \\({reason}", 10, after=t0)[1]
    finally:
        fake.running = False
        fake.join(5)
        node.close()
        stop_all(ctl)
    if phase == "nan":
        assert "hold: joint state not finite (neck_pitch); not commanding" in hold
    else:
        silent = float(re.search(r"no joint state for (\d+\.\d+) s; not commanding",
                                 hold).group(1))
        assert silent >= STALE_S, hold
    assert "resumed after" in resumed
    # held: nothing sent from the report (the test reads it later than the controller decided)
    # until the good joint states came back; no bound of the test's own on how soon
    assert spy.between(held, t1) == 0
    assert spy.between(t1, math.inf) > 0  # and went on
    assert spy.between(-math.inf, t0) > 0
    assert spy.finite  # no NaN ever reached the command topic


@pytest.mark.parametrize("mode", ["pinv", "qp strict"])
def test_warm_up_loads_the_first_ticks_kernels_before_the_robot_clock_matters(mode):
    """The first target beyond the virtual links' reach must not load numba kernels inside a
    tick of the robot's loop: fit.warm_up steps a far target too. In a fresh process (numba's
    dispatchers are process-wide: another test may have loaded them already)."""
    code = f"""
import numpy as np
from qp_gaze.config import load_config
from qp_gaze.resources import TASKS
from qp_gaze.ros2 import fit
from qp_gaze.system import build
from qp_gaze.tasks import gaze
extra = ["controller.qp.priority=strict"] if "{mode}" == "qp strict" else []
s = build(load_config(TASKS / "default.yaml", ["sim.kind=kinematic", "perception.mode=truth",
                                               *extra]), mode="{mode.split()[0]}")
fit.warm_up(s)
from qp_gaze.kernels import safety
print(len(safety.count_outside.signatures), len(gaze.pull_back.signatures),
      len(gaze.far_rows.signatures))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    counts = [int(x) for x in out[-3:]]
    # the loop's "asked" count, and the Python path (pinv, strict priority): pull_back, then
    # far_rows (the compiled soft tick carries its pulled-back rows inside its kernel: loaded
    # with the first tick anyway)
    assert counts[0] > 0 and counts[1] > 0 and counts[2] > 0, counts
