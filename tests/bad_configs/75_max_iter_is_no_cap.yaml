# expect: controller.qp.max_iter | less than or equal to 10000
base: ../../tasks/default.yaml
controller:
  qp: {max_iter: 1000000}
