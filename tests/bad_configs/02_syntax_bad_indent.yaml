# expect: - | is not valid YAML
base: ../../tasks/default.yaml
tasks:
  gaze:
    kp: 3
   weight: 1
