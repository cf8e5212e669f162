# expect: - | must be a mapping, got list
- a
- b
