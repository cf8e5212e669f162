# expect: robot.eyes | camera frame 'camera_fovea' is not a link
base: ../../tasks/default.yaml
robot:
  urdf: ../../robots/pan_tilt/head.urdf
  joints: [pan, tilt]
  locked: {mast_lift: 0.0}
  eyes: [{name: e, narrow: camera_fovea}]
  optical_axis: [0, 0, 1]
  virtual_length_m: [0.05, 10]
  virtual_speed_m_s: 20
  cameras: {camera_fovea: {width: 640, height: 480, fx: 500, fy: 500, cx: 320, cy: 240}}
tasks:
  nodding: {joint: tilt}
  teleop: {joints: [], velocity_rad_s: []}
perception: {mode: truth}
