# expect: run.settle_s | must be below run.duration_s
base: ../../tasks/default.yaml
run: {settle_s: 9, duration_s: 5}
