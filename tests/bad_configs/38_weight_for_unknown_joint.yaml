# expect: controller.joint_weights.elbow | unknown joint
base: ../../tasks/default.yaml
controller:
  joint_weights: {elbow: 2}
