# expect: model_errors | need sim.kind: mujoco
base: ../../tasks/default.yaml
model_errors: {link_offset_mm: 3}
