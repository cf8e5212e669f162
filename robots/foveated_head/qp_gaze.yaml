# qp_gaze's description of this head: which joints to control, the eyes, the cameras.
# Paths are relative to this file. Intrinsics: see README.md (640×480, square pixels).
urdf: head.urdf
mjcf: scene.xml
joints: [neck_pitch, neck_roll, neck_yaw, head_pitch, eye_tilt, left_eye_pan, right_eye_pan]
locked: {}
eyes:
  - {name: left, narrow: left_narrow, wide: left_wide}
  - {name: right, narrow: right_narrow, wide: right_wide}
optical_axis: [0, 0, 1]          # +z of the optical frame (OpenCV convention)
virtual_length_m: [0.05, 10.0]   # range of each virtual prismatic link
virtual_speed_m_s: 20.0          # speed limit of each virtual link
cameras:
  left_narrow:  {width: 640, height: 480, fx: 1646.2572851104992, fy: 1646.2572851104992, cx: 320.0, cy: 240.0}
  right_narrow: {width: 640, height: 480, fx: 1646.2572851104992, fy: 1646.2572851104992, cx: 320.0, cy: 240.0}
  left_wide:    {width: 640, height: 480, fx: 381.3611496301472, fy: 381.3611496301472, cx: 320.0, cy: 240.0}
  right_wide:   {width: 640, height: 480, fx: 381.3611496301472, fy: 381.3611496301472, cx: 320.0, cy: 240.0}
# the servos (robots/generate.py, from head.xml): the deceleration their effort limits
# give all at once in any configuration, and their lag (kv + damping)/kp: they bound
# the approach to a limit by the braking distance, and the command's change a tick;
# the deflection the others' accelerations can push a servo holding still: each joint
# stops at least that far inside its limits (README: Safety)
deceleration_rad_s2: {neck_pitch: 7.43, neck_roll: 19.3, neck_yaw: 88.3, head_pitch: 64.7, eye_tilt: 759.0, left_eye_pan: 843.0, right_eye_pan: 843.0}
servo_lag_s: {neck_pitch: 0.0509, neck_roll: 0.0509, neck_yaw: 0.0509, head_pitch: 0.0509, eye_tilt: 0.03, left_eye_pan: 0.03, right_eye_pan: 0.03}
servo_deflection_rad: {neck_pitch: 0.0107, neck_roll: 0.00746, neck_yaw: 0.00111, head_pitch: 0.00226, eye_tilt: 0.00229, left_eye_pan: 0.000624, right_eye_pan: 0.000616}
eye_joints: [eye_tilt, left_eye_pan, right_eye_pan]   # turn the cameras in the head
rest: {}                          # joint → rest angle [rad]; unlisted joints rest at 0, lengths at 1 m
