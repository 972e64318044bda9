# Protocol 4's regime study: DAgger's beta schedule under experiment=paper (retrained from
# scratch), each DAgger setting paired by seed with the indicator setting's BC.
#   sdagger study studies/regime_v4.yaml            (about 35 CPU-minutes a run, 8 runs)
# The indicator setting is experiment=paper itself, so its runs are results/v4/paper's (copied).
# Two seeds, as far as one session's cores went: raise `seeds` and rerun, and only the new
# seeds run (BC's seed 2 and every DAgger setting's seeds 2.. are not made yet).
name: regime_v4
algos: [bc, dagger]
seeds: 2
overrides: [experiment=paper]
settings:
  indicator: [++algo_presets.dagger.beta_schedule=indicator]
  linear: {overrides: [++algo_presets.dagger.beta_schedule=linear], algos: [dagger]}
  exponential: {overrides: [++algo_presets.dagger.beta_schedule=exponential], algos: [dagger]}
table: regime
baseline: indicator
