# expect: err more than one node section
a:
  ros__parameters:
    payload:
      mass: 1.0
b:
  ros__parameters:
    payload:
      mass: 2.0
