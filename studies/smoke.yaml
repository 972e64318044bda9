# A study in a minute: the smoke preset, BC and DAgger, two beta schedules, one seed.
#   sdagger study studies/smoke.yaml
name: smoke
algos: [bc, dagger]
seeds: 1
overrides: [experiment=smoke]
settings:
  linear: [++algo_presets.dagger.beta_schedule=linear]
  indicator: {overrides: [++algo_presets.dagger.beta_schedule=indicator], algos: [dagger]}
table: regime
baseline: linear
