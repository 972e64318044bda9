# The paper's comparison at one budget, pre-registered: every gated round of protocol 4
# (experiment=paper) spends exactly T = 320 labels under the budget-matched gate
# (src/sdagger_cli/algorithms/budget.py), bracketed by the random gate (the null of every gate)
# and the oracle gate (the ceiling, not deployable), beside BC and DAgger, which have no gate.
#   sdagger study studies/budget_v4.yaml --results results/v4        (60 runs, 20-40 CPU-min each)
# The seeds and each claim's one primary metric and selection rule are declared here, before any
# run; the report reads every verdict at fewer seeds as interim (src/sdagger_cli/report/declared.py).
# Every other row of the claims table is secondary.
name: budget
algos: [safedagger, selective, random, oracle, dagger, bc]
seeds: 10
overrides: [experiment=paper]
settings:
  matched: [loop.protocol=budget]
table: none
preregistered:
  seeds: 10
  claims:
    - {first: selective, second: safedagger, metric: test_l2, select: validation, side: below,
       words: "Selective SafeDAgger below SafeDAgger at the same budget (the paper's claim)"}
    - {first: safedagger, second: random, metric: test_l2, select: validation, side: below,
       words: "SafeDAgger's detector beats the random gate"}
    - {first: selective, second: random, metric: test_l2, select: validation, side: below,
       words: "Selective SafeDAgger's detector beats the random gate"}
    - {first: oracle, second: random, metric: test_l2, select: validation, side: below,
       words: "A perfect detector beats the random gate (the room a detector has here)"}
    - {first: dagger, second: bc, metric: test_l2, select: validation, side: below,
       words: "DAgger beats BC (the premise)"}
