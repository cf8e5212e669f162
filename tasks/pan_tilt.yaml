# The second head: a 2-DOF pan–tilt with one camera (not redundant: 3 task rows, 3 unknowns).
base: default.yaml
robot: ../robots/pan_tilt/qp_gaze.yaml
tasks:
  nodding: {joint: tilt}
  teleop: {joints: [], velocity_rad_s: []}
scenario:
  position_m: [1.5, 0.5, 0.9]
