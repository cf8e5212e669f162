# expect: sim.initial.neck_yaw | outside the limits
base: ../../tasks/default.yaml
sim:
  initial: {neck_yaw: 3.0}
