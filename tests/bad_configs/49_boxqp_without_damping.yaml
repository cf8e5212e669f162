# expect: controller.qp | solver boxqp needs damping > 0
base: ../../tasks/default.yaml
controller:
  qp: {solver: boxqp, damping: 0.0}
