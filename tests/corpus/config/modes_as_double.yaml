# expect: err model.modes
model:
  modes: 4.5
