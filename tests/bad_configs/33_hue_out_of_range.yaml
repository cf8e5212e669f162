# expect: perception.hsv_low.0 | less than or equal to 360
base: ../../tasks/default.yaml
perception: {hsv_low: [400, 0.5, 0.2]}
