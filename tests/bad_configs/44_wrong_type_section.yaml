# expect: tasks.gaze | valid dictionary
base: ../../tasks/default.yaml
tasks:
  gaze: 3
