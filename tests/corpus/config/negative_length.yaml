# expect: err link.length
link:
  length: -0.5
