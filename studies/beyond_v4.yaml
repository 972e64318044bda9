# The two single-network methods beyond the paper at protocol 4 (experiment=paper) under the
# budget-matched gate: every gated round spends exactly T = 320 labels (loop.protocol=budget,
# src/sdagger_cli/algorithms/budget.py; how each gate is scored: docs/protocol.md, "How the
# three beyond the paper are scored under budget matching"), against DAgger and the random gate.
# ThriftyDAgger, at 5 seeds, is studies/beyond_thrifty_v4.yaml: a study's seeds are one number
# for all its settings, and every setting must run both sides of every declared claim.
#
# Its claims read the same DAgger and random-gate runs as the pre-registered budget study
# (studies/budget_v4.yaml). That folder cannot be shared: a study writes its declaration into
# its runs folder and refuses a different one there. So the beyond folder opens with copies of
# those finished runs, the same config key for key (DAgger's may differ in loop.protocol alone,
# runs.grid.unread_keys), which the study then skips as finished (copy once the budget study's
# seeds 0-9 of both are finished, or this study runs the missing ones itself):
#   mkdir -p results/v4/beyond/matched/paper
#   cp -r results/v4/budget/matched/paper/{dagger,random} results/v4/beyond/matched/paper/
#   sdagger study studies/beyond_v4.yaml --results results/v4    (20 new runs, about 35 CPU-min each)
# The seeds and each claim's one primary metric and selection rule are declared here, before any
# run; the report reads every verdict at fewer seeds as interim (src/sdagger_cli/report/declared.py).
# Every other row of the claims table is secondary.
name: beyond
algos: [hgdagger, lazydagger, dagger, random]
seeds: 10
overrides: [experiment=paper]
settings:
  matched: [loop.protocol=budget]
table: none
preregistered:
  seeds: 10
  claims:
    - {first: hgdagger, second: dagger, metric: test_l2, select: validation, side: below,
       words: "HG-DAgger below DAgger at the same budget"}
    - {first: lazydagger, second: dagger, metric: test_l2, select: validation, side: below,
       words: "LazyDAgger below DAgger at the same budget"}
    - {first: hgdagger, second: random, metric: test_l2, select: validation, side: below,
       words: "HG-DAgger's safety-margin gate beats the random gate"}
    - {first: lazydagger, second: random, metric: test_l2, select: validation, side: below,
       words: "LazyDAgger's switch with hysteresis beats the random gate"}
