# expect: controller.joint_weights.neck_yaw | greater than 0
base: ../../tasks/default.yaml
controller:
  joint_weights: {neck_yaw: 0}
