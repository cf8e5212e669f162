# expect: controller.qp | solver boxqp solves bound-constrained QPs only; strict priority needs general constraints
base: ../../tasks/default.yaml
controller:
  qp: {solver: boxqp, priority: strict}
