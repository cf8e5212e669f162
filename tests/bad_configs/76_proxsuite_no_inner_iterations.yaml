# expect: controller.qp.proxsuite_max_iter_in | greater than or equal to 1
base: ../../tasks/default.yaml
controller:
  qp: {solver: proxsuite, proxsuite_max_iter_in: 0}
