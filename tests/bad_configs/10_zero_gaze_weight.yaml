# expect: tasks.gaze.weight | greater than 0
base: ../../tasks/default.yaml
tasks:
  gaze: {weight: 0}
