# expect: err model.modes
model:
  modes: -3
