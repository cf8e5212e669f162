# expect: controller.qp | proxsuite_max_iter × proxsuite_max_iter_in = 6000000 inner iterations per solve is no cap; allowed: ≤ 10000
base: ../../tasks/default.yaml
controller:
  qp: {solver: proxsuite, priority: strict, proxsuite_max_iter: 4000, proxsuite_max_iter_in: 1500}
