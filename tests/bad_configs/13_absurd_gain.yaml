# expect: tasks.gaze.kp | less than or equal to 1000
base: ../../tasks/default.yaml
tasks:
  gaze: {kp: 1.0e9}
