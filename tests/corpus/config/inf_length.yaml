# expect: err link.length
link:
  length: .inf
