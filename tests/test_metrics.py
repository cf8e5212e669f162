"""Ground-truth metrics: the pixel the log reports is where MuJoCo's own camera sees the target."""

from __future__ import annotations

import numpy as np
import pytest

from qp_gaze.config import load_config
from qp_gaze.loop import Loop
from qp_gaze.perception import segment
from qp_gaze.system import build
from tests.conftest import TASKS

ERRS = ["model_errors.link_offset_mm=3", "model_errors.joint_offset_deg=1",
        "model_errors.camera_mount_deg=1", "model_errors.seed=4"]


@pytest.mark.parametrize("errors", [[], ERRS], ids=["nominal", "perturbed"])
def test_logged_pixels_match_the_rendered_image(errors):
    """Render each camera of the *simulated* head and find the red target: the metric's pixel
    (from MuJoCo's camera poses, never the controller's model) agrees within 1.5 px — the
    residual is the perspective shift of a 3 cm sphere's image centre."""
    cfg = load_config(TASKS / "default.yaml", ["sim.kind=mujoco", "perception.mode=projected",
                                               *errors])
    s = build(cfg)
    loop = Loop(s)
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(4):
        q = s.model.random_configuration(rng, margin=0.35)
        s.sim.reset(q[: s.model.n_joints])
        loop.q[: s.model.n_joints] = s.sim.q
        s.model.update(loop.q)
        r = s.model.tips()[:3] + rng.normal(0, 0.05, 3)  # near where the left eye looks
        s.sim.set_target(r)
        uv = loop._ground_truth_pixels(r)
        p = cfg.perception
        for c, cam in enumerate(loop.cameras):
            if not np.all(np.isfinite(uv[c])):
                continue
            intr = s.model.cameras[cam]
            blob = segment(s.sim.render(cam, intr.width, intr.height), p.hsv_low, p.hsv_high,
                           p.min_blob_px)
            if blob is None or blob.bbox[0] <= 0 or blob.bbox[1] <= 0:
                continue  # cut by the image border
            assert np.linalg.norm(blob.uv - uv[c]) < 1.5, (cam, blob.uv, uv[c])
            checked += 1
    assert checked >= 6
    s.sim.close()


def test_model_errors_move_the_truth_not_the_controllers_belief():
    """With a perturbed head, the controller's model would put the target elsewhere than the
    simulated camera sees it; the log must follow the simulation."""
    s = build(load_config(TASKS / "default.yaml", ["sim.kind=mujoco", "perception.mode=truth",
                                                   *ERRS]))
    loop = Loop(s)
    s.model.update(loop.q)
    r = s.model.tips()[:3]
    truth = loop._ground_truth_pixels(r)
    belief = s.model.project(s.model.eyes[0].narrow, r)
    c = loop.cameras.index(s.model.eyes[0].narrow)
    assert np.allclose(belief, [320, 240], atol=1e-6)  # the model: exactly centred
    assert np.linalg.norm(truth[c] - belief) > 5.0  # the perturbed head: not
