# expect: tasks.gaze.kp | finite number
base: ../../tasks/default.yaml
tasks:
  gaze: {kp: .nan}
