# expect: limits.position_rad.neck_yaw | inside the URDF's
base: ../../tasks/default.yaml
limits:
  position_rad: {neck_yaw: [-3.0, 3.0]}
