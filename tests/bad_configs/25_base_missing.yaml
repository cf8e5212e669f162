# expect: - | file does not exist
base: no_such_base.yaml
