# expect: robot.virtual_length_m | min must be below max
base: ../../tasks/default.yaml
robot:
  urdf: ../../robots/pan_tilt/head.urdf
  joints: [pan, tilt]
  locked: {mast_lift: 0.0}
  eyes: [{name: e, narrow: camera}]
  optical_axis: [0, 0, 1]
  virtual_length_m: [10, 0.05]
  virtual_speed_m_s: 20
  cameras: {camera: {width: 640, height: 480, fx: 500, fy: 500, cx: 320, cy: 240}}
