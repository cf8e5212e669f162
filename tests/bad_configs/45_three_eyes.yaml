# expect: robot.eyes | one or two eyes
base: ../../tasks/default.yaml
robot:
  urdf: ../../robots/pan_tilt/head.urdf
  joints: [pan, tilt]
  locked: {mast_lift: 0.0}
  eyes: [{name: a, narrow: camera}, {name: b, narrow: camera}, {name: c, narrow: camera}]
  optical_axis: [0, 0, 1]
  virtual_length_m: [0.05, 10]
  virtual_speed_m_s: 20
  cameras: {camera: {width: 640, height: 480, fx: 500, fy: 500, cx: 320, cy: 240}}
