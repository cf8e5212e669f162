# expect: tasks.gaze.kpp | unknown key; allowed here: kp, weight
base: ../../tasks/default.yaml
tasks:
  gaze: {kpp: 3}
