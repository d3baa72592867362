# expect: err payload.mass
payload:
  mass: true
