"""The demo's session without a page: it imports no viser, builds from a task file, ticks, and
its setters change the running loop (what every GUI control calls)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from web import settings
from web.session import Session, View

ROOT = Path(__file__).resolve().parents[1]


def test_the_session_imports_no_viser():
    code = ("import sys; import web.session, web.inputs, web.task_files, web.settings; "
            "print('viser' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr


class Recorder(View):
    def __init__(self) -> None:
        self.calls: list[str] = []

    def rebuild(self) -> None:
        self.calls.append("rebuild")

    def show_settings(self) -> None:
        self.calls.append("settings")

    def show_target(self, p) -> None:
        self.calls.append("target")


@pytest.fixture(scope="module")
def session():
    s = Session(settings.DEFAULT_TASKS)
    yield s
    s.close()


def test_ticks_and_setters_without_a_server(session):
    view = Recorder()
    session.views = [view]
    p = session.set_target([1.2, -0.3, 1.75])
    np.testing.assert_allclose(p, [1.2, -0.3, 1.75])
    for _ in range(200):
        session.tick()
    np.testing.assert_allclose(session.loop.log.r[-1], p)
    assert max(session.narrow_errors(session.snapshot.uv)) < 2.0
    session.set_mode("pinv")
    assert session.system.controller.name == "pinv"
    session.load_file("nodding.yaml")
    assert view.calls == ["target", "settings", "rebuild", "settings"]
    with pytest.raises(ValueError):
        session.set_mode("nope")


def test_play_refuses_an_experiment_file_that_is_a_symlink_out(session, tmp_path, monkeypatch):
    """load_file refused a tasks/ file that had become a symlink out of tasks/; play did not
    check, and loaded whatever the link pointed at."""
    outside = tmp_path / "elsewhere.yaml"
    outside.write_text((settings.TASKS_DIR / "nodding.yaml").read_text())
    fake = tmp_path / "tasks"
    fake.mkdir()
    (fake / "nodding.yaml").symlink_to(outside)
    (fake / "joint_limits.yaml").symlink_to("/etc/passwd")
    monkeypatch.setattr(settings, "TASKS_DIR", fake)
    before = (session.tasks_path, session.gen, session.playing)
    for name in ("nodding.yaml", "joint_limits.yaml", "distance_sweep.yaml"):  # last: missing
        with pytest.raises(ValueError, match="not a file in tasks/"):
            session.play(name)
        assert (session.tasks_path, session.gen, session.playing) == before


def test_gaze_folder_blocking_presets_and_pixel_targets(session):
    session.load_file("default.yaml")
    m = session.system.model
    assert session.blocking_preset == "none"
    assert session.set_blocking("eyes only") == m.neck_joints
    assert session.blocking_preset == "eyes only"
    neck = [m.index(j) for j in m.neck_joints]
    before = session.loop.q[neck].copy()
    session.set_target([1.2, 0.15, 1.55])
    for _ in range(100):
        session.tick()
    np.testing.assert_array_less(np.abs(session.loop.q[neck] - before), 1e-6)
    assert session.set_blocking("none") == []
    p = session.look_at_pixel("left_wide", (420.0, 200.0))
    for _ in range(150):
        session.tick()
    m.update(session.loop.q)
    uv = m.project("left_narrow", p)
    assert np.hypot(uv[0] - 320, uv[1] - 240) < 2.0  # looked there
    session.track()
    assert session.loop.behaviour.goal is None
    with pytest.raises(ValueError, match="blocking must be one of"):
        session.set_blocking("ears only")
    with pytest.raises(ValueError, match="unknown camera"):
        session.look_at_pixel("nose", (1.0, 2.0))


def test_moving_base_switch_amplitude_and_vor(session):
    """The walking base restarts the file with its base joints (scaled amplitudes, clamped on
    the server); the VOR switch acts on the running loop and survives the restart."""
    session.load_file("default.yaml")
    session.set_target([1.5, 0.0, 1.62])
    session.set_vor(True)
    assert session.system.tasks.vor.enabled
    session.set_base_motion(on=True, scale=5.0)  # beyond the range: clamped to 2
    assert session.base_scale == settings.BASE_SCALE_MAX
    assert "clamped" in session.message or session.message.startswith("walking base")
    cfg = session.cfg
    assert session.system.sim.base_moving and cfg.base_motion.kind == "walking"
    assert cfg.base_motion.walking.bob_m == pytest.approx(2 * 0.02)
    assert session.system.tasks.vor.enabled  # kept across the restart
    session.set_target([1.5, 0.0, 1.62])
    for _ in range(150):
        session.tick()
    assert max(session.narrow_errors(session.snapshot.uv)) < 5.0
    R, p = session.snapshot.base
    assert abs(p[2]) > 0 or not np.allclose(R, np.eye(3))  # the base moves under the head
    for bad in ("yes", float("nan"), None):
        with pytest.raises(ValueError):
            session.set_vor(bad)
    with pytest.raises(ValueError):
        session.set_base_motion(scale=float("nan"))
    session.set_vor(False)
    assert not session.system.tasks.vor.enabled
    session.set_base_motion(on=False)
    assert not session.system.sim.base_moving
    session.set_vor(True)
    session.vor = None  # the next tests get the task files' own VOR setting
