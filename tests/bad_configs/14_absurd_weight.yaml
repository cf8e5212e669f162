# expect: tasks.teleop.weight | less than or equal to 1000000
base: ../../tasks/default.yaml
tasks:
  teleop: {weight: 1.0e12}
