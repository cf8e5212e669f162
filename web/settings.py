"""The demo's fixed settings: where its task files are, the choices the GUI offers, the ranges
every input is clamped to, and the rates of its threads.

``TASKS_DIR`` is the only place that says where the bundled task files live; every module
reads it from here (at call time, so a test can point it elsewhere).
"""

from __future__ import annotations

import numpy as np

from qp_gaze import resources

# ---------------------------------------------------------------------- where the files are
ROOT = resources.ROOT  # the checkout, or qp_gaze/_bundle/ of an installed wheel
TASKS_DIR = resources.TASKS
DEFAULT_TASKS = TASKS_DIR / "default.yaml"

# ---------------------------------------------------------------------- what the GUI offers
LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}
# The paper's experiments, one button each (label → task file in tasks/).
EXPERIMENTS = {
    "Distance sweep (Table I)": "distance_sweep.yaml",
    "Nodding (III-B)": "nodding.yaml",
    "Joint-limit sinusoid (III-C)": "joint_limits.yaml",
}
NODDING_MODES = ("off", "secondary", "disturbance")
# the Gaze folder's presets: joints (or groups) the blocking task holds still
BLOCKING_PRESETS = {"none": [], "eyes only": ["neck"], "neck only": ["eyes"]}
PERCEPTION_MODES = ("truth", "projected", "rendered")
# `rendered` perception renders both wide cameras at 640 × 480 at the vision rate inside the
# control tick: far from real time on a 2-core machine, so the demo starts such files on
# `projected` (the same pixels by projection, the same triangulation and filter); the
# Perception drop-down still offers `rendered`.
DEMO_PERCEPTION = {"truth": "truth", "projected": "projected", "rendered": "projected"}
COMPARE_OFF = "off"
# The model-errors switch puts head MODEL_ERRORS_SEED of the calibration study on the simulated
# head (qp_gaze.sim.model_errors.STUDY_ERRORS: links ±3 mm, joint zeros ±1°, mounts ±1°, focal
# ±2 %, principal points ±5 px); the Calibrate button calibrates it into CALIBRATION_DIR.
MODEL_ERRORS_SEED = 7  # its narrow cameras' vertical disparity is ≈ 0.02°: no floor
CALIBRATION_DIR = ROOT / "out" / "demo_calibration"
CALIBRATION_POSES = 20

# ---------------------------------------------------------------------- input ranges
# Where the target may be put [m] (world: x forward, y left, z up): in front of the head.
WORKSPACE = np.array([[0.15, 6.0], [-3.0, 3.0], [0.0, 3.5]])
WORKSPACE_TEXT = "x 0.15–6, y ±3, z 0–3.5 m"
NOD_FREQ_MAX_HZ = 2.0
# The base-motion switch puts the walking preset (tasks/default.yaml's base_motion.walking)
# under the head, its amplitudes × a scale in [0, BASE_SCALE_MAX] (restarts the loop).
BASE_SCALE_MAX = 2.0
TELEOP_MAX_RAD_S = 0.5
TELEOP_DEFAULT_WEIGHT = 0.01  # used when the task file gives teleop no weight
# (task, attribute) → (min, max) for the tuning inputs; bools are listed with None.
TUNABLE: dict[tuple[str, str], tuple[float, float] | None] = {
    ("gaze", "weight"): (1e-6, 1e3),
    ("gaze", "kp"): (0.0, 50.0),
    ("nodding", "weight"): (0.0, 1e3),
    ("nodding", "kn"): (0.0, 50.0),
    ("joint_limits", "enabled"): None,
    ("joint_limits", "weight"): (0.0, 1e3),
    ("joint_limits", "ka"): (0.0, 100.0),
    ("posture", "weight"): (0.0, 1e3),
    ("posture", "gain"): (0.0, 20.0),
    ("teleop", "weight"): (0.0, 1e3),
}

# ---------------------------------------------------------------------- rates and sizes
RENDER_SIZE = (200, 150)  # per camera [px]; the intrinsics are scaled to it
RENDER_FPS = 20.0
UI_HZ = 15.0
PLOT_EVERY = 3  # ui ticks per plot update
PLOT_WINDOW_S = 10.0
PLOT_DECIMATE = 2  # keep every 2nd control tick in the plot buffers
LOG_KEEP = 200  # trim loop.log to a fresh RunLog beyond this many rows
MAX_LAG_S = 0.5  # the control thread catches up on late ticks; beyond this it drops them
RTF_WINDOW_S = 3.0  # the real-time factor is measured over this much wall time
