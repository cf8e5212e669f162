# expect: tasks.nodding.weight | greater than or equal to 0
base: ../../tasks/default.yaml
tasks:
  nodding: {weight: -0.5}
