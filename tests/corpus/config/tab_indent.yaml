# expect: err corpus
payload:
	mass: 1.0
