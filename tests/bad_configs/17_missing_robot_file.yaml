# expect: robot | file does not exist
base: ../../tasks/default.yaml
robot: ../../robots/no_such_head/qp_gaze.yaml
