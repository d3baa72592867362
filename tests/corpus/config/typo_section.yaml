# expect: err paylod.mass
paylod:
  mass: 1.0
