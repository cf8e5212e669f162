# expect: limits.stop_margin_rad | leaves no range
base: ../../tasks/default.yaml
limits:
  position_rad: {head_pitch: [0.0, 0.003]}
  stop_margin_rad: 0.002
