# expect: run.duration_s | less than or equal to 1000000
base: ../../tasks/default.yaml
run: {duration_s: 1.0e9}
