# expect: controller.qp.priority | 'soft' or 'strict'
base: ../../tasks/default.yaml
controller:
  qp: {priority: lexicographic}
