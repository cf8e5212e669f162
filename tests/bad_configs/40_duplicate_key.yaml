# expect: - | key 'kp' is given twice
base: ../../tasks/default.yaml
tasks:
  gaze:
    kp: 10
    kp: 12
