# expect: perception.hsv_high.1 | less than or equal to 1
base: ../../tasks/default.yaml
perception: {hsv_high: [20, 255, 255]}
