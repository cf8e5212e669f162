# qp_gaze's description of the pan–tilt head: one eye, no wide camera, the mast locked.
urdf: head.urdf
mjcf: scene.xml
joints: [pan, tilt]
locked: {mast_lift: 0.1}
eyes:
  - {name: eye, narrow: camera}
optical_axis: [0, 0, 1]
virtual_length_m: [0.05, 10.0]
virtual_speed_m_s: 20.0
cameras:
  camera: {width: 640, height: 480, fx: 554.2562584220408, fy: 554.2562584220408, cx: 320.0, cy: 240.0}
rest: {}
