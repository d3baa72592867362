# expect: err payload.mass
payload:
  mass: [1, 2]
