# expect: err names.motor_joint
names:
  motor_joint: "9 lives"
