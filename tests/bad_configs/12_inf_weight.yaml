# expect: tasks.posture.weight | finite number
base: ../../tasks/default.yaml
tasks:
  posture: {weight: .inf}
