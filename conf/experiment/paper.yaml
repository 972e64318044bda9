# @package _global_
# The paper's scale: D0 of 2800, 10 x 320 queries, 10000 evaluation samples per iteration,
# and the three test tracks.
experiment: paper
data:
  d0_samples: 2800
loop:
  iterations: 10
  queries_per_iteration: 320
  test_tracks: [test1, test2, test3]
eval:
  samples: 10000
