# expect: err payload.mass
payload:
  mass: ~
