# expect: tasks.nodding.joint | not a controlled joint
base: ../../tasks/default.yaml
tasks:
  nodding: {joint: jaw}
