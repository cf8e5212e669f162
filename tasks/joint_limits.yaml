# Paper III-C (Figs 9–11): the target moves up and down 1000 mm in front of the head on a
# sinusoid of 1000 mm amplitude; the head-tilt limit is set to 0.2 rad.
# qp keeps the limit as a hard bound; pinv needs tasks.joint_limits.enabled=true to retreat.
base: default.yaml
sim: {kind: mujoco}          # the paper's closed loop: MuJoCo, and the target seen by
perception: {mode: rendered} # the wide stereo pair (--sim kinematic: perception truth or projected)
limits:
  position_rad:
    head_pitch: [-0.2, 0.2]
tasks:
  joint_limits:
    enabled: true
scenario:
  kind: sinusoid
  position_m: [1.095, 0.0, 1.62]
  amplitude_m: [0.0, 0.0, 1.0]
  frequency_hz: 0.1
run:
  duration_s: 20.0
  settle_s: 2.0
