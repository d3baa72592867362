# expect: err payload.mass
sff_twin:
  ros__parameters:
    payload:
      mass: .nan
