# Target loss and re-acquisition (run with --set perception.mode=projected for a fast run).
# 3–5 s: an occluder stands between the eyes and the target — longer than perception.hold_s +
# predict_s, so the head holds, predicts, then returns to rest; at 5 s it is seen again.
# 8–10.5 s: the target moves far to the left, out of the wide cameras' view of a head whose roll,
# yaw and eye pans are limited (±0.1, ±0.3, ±0.3 rad) (the full head could turn and follow), then comes back.
base: default.yaml
sim: {kind: mujoco}
perception: {mode: rendered}
limits:
  position_rad:
    neck_roll: [-0.1, 0.1]
    neck_yaw: [-0.3, 0.3]
    left_eye_pan: [-0.3, 0.3]
    right_eye_pan: [-0.3, 0.3]
scenario:
  kind: waypoints
  points_m: [[1.0, 0.2, 1.55], [1.0, 0.2, 1.55], [-0.3, 2.5, 1.6], [-0.3, 2.5, 1.6], [1.0, 0.2, 1.55]]
  times_s: [0.0, 8.0, 8.5, 10.0, 10.5]
  occlusion_s: [3.0, 5.0]
run:
  duration_s: 14.0
  settle_s: 2.0
