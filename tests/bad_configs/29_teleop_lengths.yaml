# expect: tasks.teleop | one value per joint
base: ../../tasks/default.yaml
tasks:
  teleop: {velocity_rad_s: [0.1]}
