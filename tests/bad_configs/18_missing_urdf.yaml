# expect: robot.urdf | does not exist
base: ../../tasks/default.yaml
robot:
  urdf: missing.urdf
  joints: [pan]
  eyes: [{name: e, narrow: camera}]
  optical_axis: [0, 0, 1]
  virtual_length_m: [0.05, 10]
  virtual_speed_m_s: 20
  cameras: {camera: {width: 640, height: 480, fx: 500, fy: 500, cx: 320, cy: 240}}
