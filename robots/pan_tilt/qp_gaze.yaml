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
# the servos (robots/generate.py, from head.xml): the deceleration their effort limits
# give all at once in any configuration, and their lag (kv + damping)/kp: they bound
# the approach to a limit by the braking distance, and the command's change a tick;
# the deflection the others' accelerations can push a servo holding still: each joint
# stops at least that far inside its limits (README: Safety)
deceleration_rad_s2: {mast_lift: 62.2, pan: 641.0, tilt: 852.0}
servo_lag_s: {mast_lift: 0.055, pan: 0.03, tilt: 0.03}
servo_deflection_rad: {mast_lift: 6.51e-05, pan: 0.0, tilt: 0.00476}
rest: {}
