# expect: - | is a directory
base: ../bad_configs
