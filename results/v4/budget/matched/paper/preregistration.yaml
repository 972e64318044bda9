# Declared by studies/budget_v4.yaml before any run (sdagger study).
seeds: 10
claims:
- first: selective
  second: safedagger
  metric: test_l2
  select: validation
  side: below
  words: Selective SafeDAgger below SafeDAgger at the same budget (the paper's claim)
- first: safedagger
  second: random
  metric: test_l2
  select: validation
  side: below
  words: SafeDAgger's detector beats the random gate
- first: selective
  second: random
  metric: test_l2
  select: validation
  side: below
  words: Selective SafeDAgger's detector beats the random gate
- first: oracle
  second: random
  metric: test_l2
  select: validation
  side: below
  words: A perfect detector beats the random gate (the room a detector has here)
- first: dagger
  second: bc
  metric: test_l2
  select: validation
  side: below
  words: DAgger beats BC (the premise)
