# expect: base | must be a file name
base: [default.yaml]
