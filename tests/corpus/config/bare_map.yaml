# expect: ok
payload:
  mass: 1
