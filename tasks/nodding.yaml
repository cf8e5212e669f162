# Paper III-B (Figs 5–7): the neck pitch nods 0.3 rad at 0.5 Hz while the head keeps the target
# in the foveal images. tasks.nodding.mode: secondary (redundancy exploited) or disturbance
# (applied to the joint behind the controller's back). Compare with --set tasks.nodding.mode=...
base: default.yaml
sim: {kind: mujoco}          # the paper's closed loop: MuJoCo, and the target seen by
perception: {mode: rendered} # the wide stereo pair (--sim kinematic: perception truth or projected)
tasks:
  nodding:
    mode: secondary
scenario:
  kind: static
  position_m: [1.0, 0.0, 1.62]
run:
  duration_s: 10.0
  settle_s: 2.0
