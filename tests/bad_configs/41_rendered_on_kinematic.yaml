# expect: perception.mode | rendered perception needs images
base: ../../tasks/default.yaml
sim: {kind: kinematic}
perception: {mode: rendered}
