# expect: run.seed | greater than or equal to 0
base: ../../tasks/default.yaml
run: {seed: -1}
