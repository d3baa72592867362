# expect: err corpus
payload:
  mass: 1.0
  mass: 2.0
