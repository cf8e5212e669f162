# A head on a walking body (issue 16): the walking preset under the head, a static target
# 1.5 m ahead at eye height, the VOR on, the target seen by the wide stereo pair (rendered).
# `--set tasks.vor.enabled=false` gives the visual loop alone; tasks/base_yaw.yaml is a pure
# base-yaw oscillation. The filter runs in the world (the base pose carries the cameras there),
# so its σ_a is the target's own acceleration: 0.2 m/s² for a target that stands still.
base: default.yaml

sim:
  kind: mujoco

perception:
  mode: rendered
  filter: {accel_sigma_m_s2: 0.2}

base_motion:
  kind: walking

tasks:
  vor:
    enabled: true

scenario:
  kind: static
  position_m: [1.5, 0.0, 1.62]

run:
  duration_s: 4.0
  settle_s: 1.0
