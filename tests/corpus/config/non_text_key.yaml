# expect: err parameter names must be text
1: 2
