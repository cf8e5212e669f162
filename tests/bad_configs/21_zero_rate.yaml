# expect: controller.rate_hz | greater than 0
base: ../../tasks/default.yaml
controller: {rate_hz: 0}
