# @package _global_
# Protocol 2's settings, kept as a named regime (the ten-seed study of results/paper): D0 of
# 2800 collected with the AR(1) perturbation of data=default (DART-like, Laskey et al. 2017),
# epochs that end on their partial batch, 4 evaluation cars, DAgger's linear beta and the best
# pi_i over the validation set. Under this code it computes what protocol 2 computed
# (docs/CHANGELOG.md, version 3; version 4 changed only experiment=paper); its runs record
# this code's protocol_version, so the report never mixes them with version 2's records.
defaults:
  - override /data: default
experiment: paper_v2
data:
  d0_samples: 2800
train:
  last_batch: keep
loop:
  iterations: 10
  queries_per_iteration: 320
  select: validation
  test_tracks: [test1, test2, test3]
  stress_tracks: [stress_tight, stress_narrow, stress_chicane, stress_clockwise, stress_mix]
eval:
  samples: 10000
  cars: 4
algo_presets:
  dagger:
    beta_schedule: linear
  dagger_x5:
    beta_schedule: linear
