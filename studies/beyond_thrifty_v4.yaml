# ThriftyDAgger at protocol 4 (experiment=paper) under the budget-matched gate (loop.protocol=
# budget; its novelty-and-risk score: docs/protocol.md, "How the three beyond the paper are
# scored under budget matching"), at 5 seeds, declared at 5: against DAgger, the random gate and
# EnsembleDAgger, both five-network learners. Its own study because a study's seeds are one
# number for all its settings (HG- and LazyDAgger's 10 are studies/beyond_v4.yaml).
#
# Its claims read the same runs as the pre-registered budget study (studies/budget_v4.yaml) and
# the paper's gate (results/v4/paper): the folder opens with copies of the finished DAgger and
# random-gate runs of results/v4/budget/matched/paper and of EnsembleDAgger's v4 runs, which
# labels every state it visits and has no gate score, so its paper-protocol runs stand under
# loop.protocol=budget (runs.grid.unread_keys); the study skips them as finished (copy once
# the budget study's seeds 0-4 of DAgger and the random gate are finished):
#   mkdir -p results/v4/beyond_thrifty/matched/paper
#   cp -r results/v4/budget/matched/paper/{dagger,random} results/v4/paper/ensembledagger \
#         results/v4/beyond_thrifty/matched/paper/
#   sdagger study studies/beyond_thrifty_v4.yaml --results results/v4
#     (5 new ThriftyDAgger runs; about 250 CPU-min each at protocol 2). train.member_workers=2
#     trains the five members two at a time; it changes no metric (config.schema.RUN_ONLY_KEYS),
#     so the copied runs stand.
# The seeds and each claim's one primary metric and selection rule are declared here, before any
# run; the report reads every verdict at fewer seeds as interim (src/sdagger_cli/report/declared.py).
name: beyond_thrifty
algos: [thriftydagger, ensembledagger, dagger, random]
seeds: 5
overrides: [experiment=paper, train.member_workers=2]
settings:
  matched: [loop.protocol=budget]
table: none
preregistered:
  seeds: 5
  claims:
    - {first: thriftydagger, second: dagger, metric: test_l2, select: validation, side: below,
       words: "ThriftyDAgger below DAgger at the same budget"}
    - {first: thriftydagger, second: random, metric: test_l2, select: validation, side: below,
       words: "ThriftyDAgger's novelty-and-risk gate beats the random gate"}
    - {first: thriftydagger, second: ensembledagger, metric: test_l2, select: validation,
       side: below, words: "ThriftyDAgger below EnsembleDAgger, both five-network learners"}
