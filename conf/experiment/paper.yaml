# @package _global_
# The paper's scale: D0 of 2800, 10 x 320 queries, 10000 evaluation samples per iteration,
# the three test tracks, and (ours, beyond the paper) the stress suite of tracks/README.md.
experiment: paper
data:
  d0_samples: 2800
loop:
  iterations: 10
  queries_per_iteration: 320
  test_tracks: [test1, test2, test3]
  stress_tracks: [stress_tight, stress_narrow, stress_chicane, stress_clockwise, stress_mix]
eval:
  samples: 10000
