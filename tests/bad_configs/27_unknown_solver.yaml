# expect: controller.qp.solver | 'osqp', 'daqp', 'proxsuite' or 'boxqp'
base: ../../tasks/default.yaml
controller:
  qp: {solver: gurobi}
