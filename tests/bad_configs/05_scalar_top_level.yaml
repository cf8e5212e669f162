# expect: - | must be a mapping, got str
just a string
