# expect: controller.qp.solver | 'osqp', 'daqp' or 'proxsuite'
base: ../../tasks/default.yaml
controller:
  qp: {solver: gurobi}
