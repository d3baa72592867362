# expect: err payload.mass
payload:
  mass: !kg 1.0
