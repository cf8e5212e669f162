# Paper Table I: the target straight ahead of the eyes at 30, 50, 100, 200 and 400 cm,
# each held for dwell_s; the narrow-image position is read after settling.
base: default.yaml
sim: {kind: mujoco}          # the paper's closed loop: MuJoCo, and the target seen by
perception: {mode: rendered} # the wide stereo pair (--sim kinematic: perception truth or projected)
scenario:
  kind: steps
  points_m:
    - [0.395, 0.0, 1.62]
    - [0.595, 0.0, 1.62]
    - [1.095, 0.0, 1.62]
    - [2.095, 0.0, 1.62]
    - [4.095, 0.0, 1.62]
  dwell_s: 3.0
run:
  duration_s: 15.0
  settle_s: 1.5          # per step: metrics from settle_s after each step change
