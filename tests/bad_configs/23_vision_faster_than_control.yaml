# expect: perception.rate_hz | must not exceed controller.rate_hz
base: ../../tasks/default.yaml
perception: {rate_hz: 500}
