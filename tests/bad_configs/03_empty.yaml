# expect: - | is empty
