# expect: controller.mode | 'qp', 'pinv' or 'placo'
base: ../../tasks/default.yaml
controller: {mode: lqr}
