# expect: err payload.colour
payload:
  colour: red
