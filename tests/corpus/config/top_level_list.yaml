# expect: err corpus
- 1
- 2
