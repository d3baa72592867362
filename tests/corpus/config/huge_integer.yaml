# expect: err payload.mass
payload:
  mass: 123456789012345678901234567890
