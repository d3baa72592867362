# expect: err parameter `x`
x: &a [1]
payload:
  mass: *a
