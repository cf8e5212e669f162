"""The browser demo's server side, without a browser: build the app on a free port, drive its
GUI callbacks (gizmo drag, mode, nodding, teleop, tuning, task file, experiments, reset) and check
that the running loop sees each change."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from tests.browser import wait_for
from tests.processes import wait_gone
from web import app as web_app
from web import render_worker, settings


@pytest.fixture(scope="module")
def demo():
    d = web_app.Demo(web_app.DEFAULT_TASKS, host="127.0.0.1", port=0, start=False)
    yield d
    d.stop()


def ticks(demo, n: int) -> None:
    for _ in range(n):
        demo.session.tick()


def test_binds_localhost_on_a_free_port(demo):
    assert demo.server.get_host() == "127.0.0.1"
    assert demo.port > 0
    assert demo.url == f"http://127.0.0.1:{demo.port}"


def test_starts_on_mujoco_at_the_yaml_rate(demo):
    from qp_gaze.sim.mujoco import MujocoSim

    assert isinstance(demo.session.system.sim, MujocoSim)
    assert demo.session.loop.dt == pytest.approx(1.0 / demo.session.cfg.controller.rate_hz)
    assert demo.panel.mode_dd.value == demo.session.cfg.controller.mode
    assert demo.panel.param_in[("gaze", "kp")].value == demo.session.cfg.tasks.gaze.kp
    assert demo.session.system.tasks.teleop.weight > 0


def test_drag_moves_the_target_and_the_head_follows(demo):
    demo.session.reset()
    ticks(demo, 150)
    p = np.array([1.2, -0.3, 1.75])
    used = demo.session.drag_target(p)
    np.testing.assert_allclose(used, p)
    np.testing.assert_allclose(demo.scene.gizmo.position, p)
    np.testing.assert_allclose(demo.panel.target_in.value, p, atol=1e-3)
    ticks(demo, 250)
    np.testing.assert_allclose(demo.session.loop.log.r[-1], p)
    # tracked: near the image centre
    assert max(demo.session.narrow_errors(demo.session.snapshot.uv)) < 2.0
    assert demo.session.snapshot.sim_q[2] < -0.05  # neck yaw turned right (y < 0)


def test_target_input_is_range_checked(demo):
    used = demo.session.set_target([100.0, 0.0, -5.0])
    np.testing.assert_allclose(used, [settings.WORKSPACE[0, 1], 0.0, settings.WORKSPACE[2, 0]])
    demo.panel.target_in.value = (1.0, 0.2, 1.6)  # what the GUI's vector input does
    np.testing.assert_allclose(demo.session.system.scenario.position_m, [1.0, 0.2, 1.6])
    with pytest.raises(ValueError):
        demo.session.set_target([math.nan, 0, 1])


def test_mode_switch_rebuilds_the_controller(demo):
    for mode in ("pinv", "placo", "qp"):
        demo.panel.mode_dd.value = mode  # the dropdown's callback
        assert demo.session.system.controller.name == mode
        ticks(demo, 5)
        assert demo.session.loop.log.status[-1] == "solved"
    with pytest.raises(ValueError):
        demo.session.set_mode("nope")


def test_nodding_switches_and_moves_the_neck(demo):
    demo.session.reset()
    nod = demo.session.system.tasks.nodding
    demo.panel.nod_amp.value = 0.25
    demo.panel.nod_freq.value = 1.0
    demo.panel.nod_dd.value = "secondary"
    assert (nod.mode, nod.amplitude_rad, nod.frequency_hz) == ("secondary", 0.25, 1.0)
    i = demo.session.system.model.index(nod.joint)
    qs = []
    for _ in range(100):
        demo.session.tick()
        qs.append(demo.session.loop.q[i])
    assert max(qs) > 0.1  # the neck pitch swings
    assert max(demo.session.narrow_errors(demo.session.snapshot.uv)) < 5.0  # while the gaze holds
    demo.panel.nod_dd.value = "disturbance"
    assert nod.mode == "disturbance"
    # clamped to the joint and to ≥ 0
    demo.session.set_nodding(amplitude_rad=5.0, frequency_hz=-1.0)
    assert nod.amplitude_rad == pytest.approx(demo.session.nod_amplitude_max)
    assert nod.frequency_hz == 0.0
    with pytest.raises(ValueError):
        demo.session.set_nodding(mode="sideways")
    demo.panel.nod_dd.value = "off"
    assert nod.mode == "off"


def test_teleop_drives_the_neck_in_the_null_space(demo):
    demo.session.reset()
    ticks(demo, 100)
    tel = demo.session.system.tasks.teleop
    yaw = tel.joints.index("neck_yaw")
    i = demo.session.system.model.index("neck_yaw")
    q_before = demo.session.loop.q[i]
    demo.panel.teleop_sliders[yaw].value = 0.3
    assert tel.velocity_rad_s[yaw] == pytest.approx(0.3)
    ticks(demo, 100)
    assert demo.session.loop.q[i] - q_before > 0.05
    assert max(demo.session.narrow_errors(demo.session.snapshot.uv)) < 5.0
    demo.session.set_teleop([9.0, -9.0, 0.0])  # clamped to ±TELEOP_MAX_RAD_S
    np.testing.assert_allclose(tel.velocity_rad_s, [0.5, -0.5, 0.0])
    demo.panel.teleop_stop.value = True  # a server-side click runs the button's callbacks
    np.testing.assert_allclose(tel.velocity_rad_s, 0.0)


def test_tuning_is_live_and_range_checked(demo):
    demo.panel.param_in[("gaze", "kp")].value = 4.0
    assert demo.session.system.tasks.gaze.kp == 4.0
    demo.session.set_param("gaze", "kp", 1e6)
    assert demo.session.system.tasks.gaze.kp == 50.0
    demo.panel.param_in[("gaze", "weight")].value = 2.0
    assert demo.session.system.tasks.gaze.weight == 2.0
    demo.panel.param_in[("joint_limits", "enabled")].value = True
    assert demo.session.system.tasks.joint_limits.enabled is True
    with pytest.raises(ValueError):
        demo.session.set_param("gaze", "nope", 1.0)


def test_load_a_task_file(demo):
    assert "joint_limits.yaml" in demo.session.files
    demo.panel.file_dd.value = "joint_limits.yaml"
    assert demo.session.tasks_path.name == "joint_limits.yaml"
    m = demo.session.system.model
    i = m.index("head_pitch")
    assert (m.lower[i], m.upper[i]) == (-0.2, 0.2)  # the file's narrower limit
    assert demo.panel.joint_sliders["head_pitch"].max == pytest.approx(0.2)
    assert demo.session.system.tasks.joint_limits.enabled
    # loaded, not played: the target is dragged
    assert demo.session.system.scenario.kind == "static"
    with pytest.raises(ValueError):
        demo.session.load_file("../../etc/passwd")


def test_perception_mode(demo):
    # the file asks for rendered: the demo starts on projected
    demo.session.load_file("nodding.yaml")
    assert demo.session.system.cfg.perception.mode == "projected"
    assert demo.panel.perception_dd.value == "projected"
    ticks(demo, 30)
    assert demo.session.snapshot.perception == "seen"
    demo.panel.perception_dd.value = "truth"
    assert demo.session.system.cfg.perception.mode == "truth"
    ticks(demo, 3)
    assert demo.session.snapshot.perception == "truth"
    with pytest.raises(ValueError):
        demo.session.set_perception("telepathy")


def test_experiments_play_their_scenario_and_reset(demo):
    demo.session.play("distance_sweep.yaml")
    assert demo.session.playing == "distance_sweep.yaml"
    assert demo.session.system.scenario.kind == "steps"
    ticks(demo, 350)  # past the first 3 s step
    np.testing.assert_allclose(demo.session.loop.log.r[-1], [0.595, 0.0, 1.62])
    demo.scene.update()  # the gizmo follows a playing scenario
    np.testing.assert_allclose(demo.scene.gizmo.position, [0.595, 0.0, 1.62])
    demo.session.drag_target([1.0, 0.0, 1.6])  # dragging takes over
    assert demo.session.playing is None and demo.session.system.scenario.kind == "static"

    demo.panel.play_buttons["nodding.yaml"].value = True  # clicking the button (server side)
    assert demo.session.playing == "nodding.yaml"
    assert demo.session.system.tasks.nodding.mode == "secondary"
    assert demo.panel.nod_dd.value == "secondary"
    ticks(demo, 20)
    k_before = demo.session.loop.k
    demo.session.reset()
    assert demo.session.loop.k == 0 < k_before
    np.testing.assert_allclose(demo.session.loop.q, demo.session.system.q0)


def test_compare_mode_runs_a_second_head_on_the_same_target(demo):
    demo.session.load_file("default.yaml")
    demo.panel.compare_dd.value = "pinv"
    assert demo.session.compare is not None
    cs, cl = demo.session.compare
    assert cs.controller.name == "pinv" and cs.scenario is demo.session.system.scenario
    assert demo.scene.compare_head is not None
    p = np.array([1.1, 0.25, 1.5])
    demo.session.drag_target(p)
    ticks(demo, 200)
    np.testing.assert_allclose(cl.log.r[-1], p)
    assert demo.session.snapshot.compare_err < 2.0
    demo.scene.update()
    demo.panel.compare_dd.value = "off"
    assert demo.session.compare is None and demo.scene.compare_head is None


def test_logs_stay_bounded(demo):
    ticks(demo, settings.LOG_KEEP + 50)
    assert len(demo.session.loop.log.t) <= settings.LOG_KEEP + 1
    n = int(settings.PLOT_WINDOW_S * demo.session.cfg.controller.rate_hz / settings.PLOT_DECIMATE)
    assert len(demo.session.plot["t"]) <= n


def test_render_mosaic_marks_centre_and_target(demo):
    from qp_gaze.sim.mujoco import MujocoSim

    m, cfg = demo.session.system.model, demo.session.cfg
    n = m.n_joints
    shadow = MujocoSim(cfg.robot.mjcf, m.joint_names, m.lower[:n], m.upper[:n],
                       cfg.sim.physics_hz, cfg.controller.rate_hz, locked=dict(cfg.robot.locked))
    try:
        shadow.reset(demo.session.system.sim.q)
        shadow.set_target(demo.session.system.sim.target)
        setup = render_worker.setup_message(demo.session.system, settings.RENDER_SIZE)
        img = render_worker.mosaic(shadow, setup[2], setup[3], setup[4])
    finally:
        shadow.close()
    W, H = settings.RENDER_SIZE
    assert img.shape == (2 * H, 2 * W, 3)
    assert img.std() > 5  # an actual picture


def test_threads_run_paced_and_stop():
    """The control thread runs, is paced (never faster than real time: a pacing bug shows on
    any machine) and the status shows the RTF it measures; how close to 1 it gets depends on
    the machine's load, so that is a figure (test-artifacts/web_threads.json), not an assert
    (≈ 1.00 on a quiet machine)."""
    d = web_app.Demo(web_app.DEFAULT_TASKS, port=0)
    threads = list(d.runner.threads)
    assert len(threads) == 3
    try:
        # past the start: EGL contexts, first renders, and the first qp tick compiling the
        # OSQP kernel (uncached; seconds on a loaded machine)
        wait_for(lambda: d.session.stats.ticks > 100, timeout=120, what="100 control ticks")
        t0, w0 = d.session.loop.t, time.perf_counter()
        time.sleep(2.0)
        rtf = (d.session.loop.t - t0) / (time.perf_counter() - w0)
        shown = d.session.stats.real_time_factor()
        assert 0.0 < rtf < 1.1, rtf
        assert abs(shown - rtf) < 0.25, (shown, rtf)  # the status measures the same thing
        wait_for(lambda: d.session.stats.camera_fps() > 0, timeout=60, what="camera frames")
        fps = d.session.stats.camera_fps()
        assert "RTF" in d.panel.status_md.content
        artifacts = Path(__file__).resolve().parents[1] / "test-artifacts"
        artifacts.mkdir(exist_ok=True)
        (artifacts / "web_threads.json").write_text(json.dumps(
            {"real_time_factor": rtf, "shown": shown, "camera_fps": fps,
             "load_1min": os.getloadavg()[0]}, indent=1))
    finally:
        d.stop()
    assert all(not th.is_alive() for th in threads)


def test_the_render_worker_exits_when_its_parent_dies():
    """The demo is killed (os._exit: no atexit, no daemon clean-up): its render worker must
    not live on. It waits for messages, sees the pipe close or its parent change, and exits."""
    root = Path(__file__).resolve().parents[1]
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(root)!r})
        from web import render_worker
        proc, conn = render_worker.start()
        print(proc.pid, flush=True)
        os._exit(0)
    """)
    # the worker inherits the parent's stdout: read its pid line, not the pipe to its end
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              text=True)
    pid = int(parent.stdout.readline())
    assert parent.wait(timeout=120) == 0
    parent.stdout.close()
    assert wait_gone(pid, 60.0), f"orphaned render worker {pid} still running"


def test_main_rejects_a_bad_task_file(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: nowhere.yaml\n")
    assert web_app.main(["--port", "0", "--tasks", str(bad)]) == 2
    assert "error" in capsys.readouterr().err


def test_main_warns_on_a_public_host(monkeypatch, capsys):
    class Stop(Exception):
        pass

    def fake_demo(*_a, **_k):
        raise Stop

    monkeypatch.setattr(web_app, "Demo", fake_demo)
    with pytest.raises(Stop):
        web_app.main(["--host", "0.0.0.0", "--port", "0"])
    assert "warning" in capsys.readouterr().err


def test_a_yml_task_file_starts_and_is_offered(tmp_path, monkeypatch):
    """The GUI offered only tasks/*.yaml, so a start file named .yml (not among the drop-down's
    options) crashed the demo at start-up."""
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    robot = (settings.ROOT / "robots" / "foveated_head" / "qp_gaze.yaml").resolve()
    text = (settings.TASKS_DIR / "default.yaml").read_text()
    (tasks / "default.yaml").write_text(text.replace("../robots/foveated_head/qp_gaze.yaml",
                                                     str(robot)))
    (tasks / "mine.yml").write_text("base: default.yaml\ntasks: {gaze: {kp: 7.0}}\n")
    monkeypatch.setattr(settings, "TASKS_DIR", tasks)
    d = web_app.Demo(tasks / "mine.yml", port=0, start=False, render=False)
    try:
        assert d.session.files == ["default.yaml", "mine.yml"]
        assert d.panel.file_dd.value == "mine.yml"
        assert d.session.system.tasks.gaze.kp == 7.0
        d.panel.file_dd.value = "default.yaml"  # the drop-down loads either
        assert d.session.tasks_path.name == "default.yaml"
        d.session.load_file("mine.yml")
        assert d.session.system.tasks.gaze.kp == 7.0 and d.panel.file_dd.value == "mine.yml"
    finally:
        d.stop()


def test_camera_views_show_model_errors_and_the_occluder():
    """The views were rendered from the nominal MJCF, sent only the joints and the target: a
    perturbed head looked perfect, and in target_loss.yaml they showed the target during the
    occlusion. Now the worker renders a copy of the running sim's model from its full state:
    its mosaic is the one drawn from the sim itself, pixel for pixel."""
    from qp_gaze.config import load_config
    from qp_gaze.loop import Loop
    from qp_gaze.system import build

    cfg = load_config(settings.TASKS_DIR / "target_loss.yaml", [
        "perception.mode=projected", "model_errors.link_offset_mm=4",
        "model_errors.joint_offset_deg=1.5", "model_errors.camera_mount_deg=2"])
    system = build(cfg, sim="mujoco")
    proc, conn = render_worker.start()
    try:
        loop = Loop(system)
        while loop.t < 3.5:  # the occluder stands between the eyes and the target at 3-5 s
            loop.tick()
        sim = system.sim
        wide = [e.wide for e in system.model.eyes]
        assert sim.errors.any and not any(sim.target_visible(c) for c in wide)
        setup = render_worker.setup_message(system, settings.RENDER_SIZE)
        conn.send(setup)
        conn.send(render_worker.frame_message(sim))
        assert conn.poll(120), "no frame from the render worker"
        got = conn.recv()
        assert not isinstance(got, str), got  # an error from the worker
        want = render_worker.mosaic(sim, *setup[2:])
        assert got.shape == want.shape
        assert np.array_equal(got, want), f"{np.mean(got != want):.3f} of the pixels differ"
    finally:
        conn.send(("stop",))
        proc.join(timeout=10)
        system.sim.close()


def test_a_stopped_render_worker_does_not_stop_the_control_thread(monkeypatch):
    """The render thread sent the worker its setup (the sim's model, ~5 MB pickled) while
    holding the session's lock: until the worker read it all, no control tick could run. The
    worker (a real process) is stopped with SIGSTOP here, so it reads nothing at all."""
    started = []
    real_start = render_worker.start

    def start_stopped():
        proc, conn = real_start()
        os.kill(proc.pid, signal.SIGSTOP)
        started.append(proc)
        return proc, conn

    monkeypatch.setattr(render_worker, "start", start_stopped)
    d = web_app.Demo(settings.DEFAULT_TASKS, port=0)
    try:
        wait_for(lambda: started, timeout=60, what="the render worker")
        k = d.session.stats.ticks
        wait_for(lambda: d.session.stats.ticks > k + 100, timeout=120,
                 what="control ticks while the render worker reads nothing")
        assert len(d.session.stats.frames) == 0
        os.kill(started[0].pid, signal.SIGCONT)
        wait_for(lambda: len(d.session.stats.frames) > 0, timeout=120,
                 what="camera frames once the worker runs")
    finally:
        for proc in started:
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGCONT)
        d.stop()
