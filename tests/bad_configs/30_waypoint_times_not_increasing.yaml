# expect: scenario | times_s must increase strictly
base: ../../tasks/default.yaml
scenario:
  kind: waypoints
  points_m: [[1, 0, 1.6], [1, 0.2, 1.6]]
  times_s: [2.0, 1.0]
