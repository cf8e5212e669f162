# expect: tasks.gaze.kp | valid number
base: ../../tasks/default.yaml
tasks:
  gaze: {kp: fast}
