# expect: scenario | needs at least one entry in points_m
base: ../../tasks/default.yaml
scenario: {kind: steps, points_m: []}
