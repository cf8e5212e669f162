# expect: limits.position_rad.head_pitch | non-empty range inside the URDF's
base: ../../tasks/default.yaml
limits:
  position_rad: {head_pitch: [0.3, 0.1]}
