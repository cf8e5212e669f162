# expect: - | is not valid YAML (line
base: ../../tasks/default.yaml
tasks:
  gaze: {kp: 3
