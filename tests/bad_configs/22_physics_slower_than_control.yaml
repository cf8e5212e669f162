# expect: sim.physics_hz | must be at least controller.rate_hz
base: ../../tasks/default.yaml
sim: {kind: mujoco, physics_hz: 50}
