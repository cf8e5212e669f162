# expect: extras | unknown key; allowed here: controller
base: ../../tasks/default.yaml
extras: {a: 1}
