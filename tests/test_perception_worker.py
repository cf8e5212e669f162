"""The render worker (qp_gaze.perception.worker): the first wide camera rendered and segmented in
another process gives the same pixels and blobs as in this one; the closed loop with it logs
the same run as without; workers stop when closed, collected, or orphaned, and never pile up."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import textwrap
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (before mujoco is imported)

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.loop import Loop
from qp_gaze.perception import worker as worker_mod
from qp_gaze.perception.segment import segment_tracked
from qp_gaze.perception.worker import CameraWorker
from qp_gaze.system import build
from tests.processes import gone, wait_gone

ROOT = Path(__file__).resolve().parents[1]
RENDERED = ["sim.kind=mujoco", "perception.mode=rendered"]


@pytest.fixture(scope="module")
def system():
    """A perturbed head (the worker must mirror the sim's model, not the MJCF file)."""
    s = build(load_config(ROOT / "tasks" / "nodding.yaml", [
        *RENDERED, "model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
        "model_errors.camera_mount_deg=1", "model_errors.seed=3"]))
    yield s
    s.perception.close()
    s.sim.close()


def test_worker_renders_and_segments_like_this_process(system):
    """Bit for bit: the worker's image equals sim.render's, and its blob (whole image, then
    in the tracking window) equals segment_tracked on that image — at random head poses with
    the target seen, half out of the image, behind the head, and hidden by the occluder."""
    sim, p, m = system.sim, system.perception, system.model
    cam = p.cameras[0]
    w = CameraWorker(sim.model, cam, 640, 480, p.hsv_low, p.hsv_high, p.min_blob_px)
    rng = np.random.default_rng(4)
    seen = 0
    try:
        for k in range(10):
            sim.reset(m.random_configuration(rng, margin=0.3)[: m.n_joints])
            R, pos = sim.camera_pose(cam)
            targets = [pos + R @ np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 1.0]),
                       pos + R @ np.array([0.9, 0.0, 1.0]),  # at the image's edge
                       pos - R[:, 2]]  # behind the camera
            for target in targets:
                sim.set_target(target)
                sim.set_occluder(pos + 0.5 * (target - pos) if k == 3 else None)
                box = None
                for _ in range(2):  # whole image, then the window around the blob
                    w.submit(sim.render_state(), box, image=True)
                    blob, image = w.result()
                    local = sim.render(cam, 640, 480, skybox=False)
                    assert np.array_equal(image, local)
                    want = segment_tracked(local, box, p.hsv_low, p.hsv_high, p.min_blob_px)
                    assert (blob is None) == (want is None)
                    if blob is not None:
                        assert np.array_equal(blob.uv, want.uv)
                        assert (blob.pixel_count, blob.bbox) == (want.pixel_count, want.bbox)
                        seen += 1
                        box = blob.bbox
    finally:
        w.close()
    assert seen >= 10  # the comparison covered blobs, not only empty images


def test_closed_loop_with_the_worker_logs_the_same_run():
    """0.5 s of nodding (30 frames): the loop starts a worker and logs exactly what the loop
    rendering both cameras itself logs."""
    logs = []
    for parallel in (True, False):
        s = build(load_config(ROOT / "tasks" / "nodding.yaml", RENDERED))
        loop = Loop(s)
        assert (s.perception._worker is not None) and s.perception._worker.alive
        if not parallel:
            s.perception.close()
        try:
            logs.append(loop.run(duration_s=0.5))
        finally:
            s.perception.close()
            s.sim.close()
    a, b = (log.arrays() for log in logs)
    for key in ("r_est", "q", "qdot", "uv"):
        assert np.array_equal(a[key], b[key], equal_nan=True), key
    assert logs[0].perception == logs[1].perception
    assert logs[0].perception.count("seen") > 25


def test_workers_stop_when_closed_or_collected_and_never_pile_up(system):
    sim, p = system.sim, system.perception
    args = (sim.model, p.cameras[0], 640, 480, p.hsv_low, p.hsv_high, p.min_blob_px)
    a = CameraWorker(*args)
    pid = a.pid
    a.close()
    a.close()  # idempotent
    assert not a.alive and gone(pid)
    with pytest.raises(RuntimeError, match="closed"):
        a.submit(sim.render_state(), None)
    b = CameraWorker(*args)
    pid = b.pid
    del b
    gc.collect()
    assert wait_gone(pid)
    workers = [CameraWorker(*args) for _ in range(worker_mod.MAX_WORKERS + 1)]
    try:
        assert not workers[0].alive and gone(workers[0].pid)  # the oldest made room
        assert all(w.alive for w in workers[1:])
    finally:
        for w in workers:
            w.close()
    assert all(gone(w.pid) for w in workers)


def test_a_worker_exits_when_its_parent_dies():
    """The parent ends without closing anything (os._exit): the worker sees its socket close."""
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(ROOT)!r})
        os.environ.setdefault("MUJOCO_GL", "egl")
        from qp_gaze.config import load_config
        from qp_gaze.system import build
        s = build(load_config({str(ROOT / "tasks" / "nodding.yaml")!r}, {RENDERED!r}))
        s.perception.prepare(s.sim)
        print(s.perception._worker.pid, flush=True)
        os._exit(0)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=300)
    pid = int(out.stdout.split()[-1])
    assert wait_gone(pid), f"orphaned render worker {pid} still running"


def test_worker_errors_are_reported_with_the_cause(system):
    sim, p = system.sim, system.perception
    with pytest.raises(RuntimeError, match="no_such_camera"):
        CameraWorker(sim.model, "no_such_camera", 640, 480, p.hsv_low, p.hsv_high, 3)
    w = CameraWorker(sim.model, p.cameras[0], 640, 480, p.hsv_low, p.hsv_high, 3)
    try:
        qpos, mocap_pos, mocap_quat = sim.render_state()
        w.submit((qpos[:2], mocap_pos, mocap_quat), None)  # wrong shape
        with pytest.raises(RuntimeError, match="failed"):
            w.result()
        assert not w.alive  # a failed worker is closed; perception renders here again
    finally:
        w.close()


def test_both_processes_render_single_threaded_unless_told_otherwise(system, monkeypatch):
    """Two llvmpipe thread pools on two cores slow each other down: starting a worker sets
    LP_NUM_THREADS=0 for it and for this process, unless the user set a value. (llvmpipe's
    pixels do not depend on its thread count: measured identical with and without threads.)"""
    sim, p = system.sim, system.perception
    for preset in (None, "1"):
        if preset is None:
            monkeypatch.delenv("LP_NUM_THREADS", raising=False)
        else:
            monkeypatch.setenv("LP_NUM_THREADS", preset)
        w = CameraWorker(sim.model, p.cameras[0], 640, 480, p.hsv_low, p.hsv_high, 3)
        try:
            with open(f"/proc/{w.pid}/environ", "rb") as f:
                env = dict(e.split(b"=", 1) for e in f.read().split(b"\0") if b"=" in e)
            want = "0" if preset is None else preset
            assert env[b"LP_NUM_THREADS"] == want.encode() and os.environ["LP_NUM_THREADS"] == want
        finally:
            w.close()
