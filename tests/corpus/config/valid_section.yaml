# expect: ok
sff_twin:
  ros__parameters:
    payload:
      mass: 0.9
