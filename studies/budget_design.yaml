# Which budget-matched gate design (src/sdagger_cli/algorithms/budget.py): the threshold
# re-estimated within the round (loop.protocol=budget) or the pool of a drive alone
# (loop.protocol=budget_pool), each with SafeDAgger and the random gate at two seeds of
# protocol 4 (experiment=paper). Chosen on: labels spent (every round T), the fills, and how far
# SafeDAgger's gate departs from the random one under each (docs/protocol.md, "Budget-matched
# gates").
#   sdagger study studies/budget_design.yaml --results results/v4       (8 runs)
name: budget_design
algos: [safedagger, random]
seeds: 2
overrides: [experiment=paper]
settings:
  threshold: [loop.protocol=budget]
  pool: [loop.protocol=budget_pool]
table: none
