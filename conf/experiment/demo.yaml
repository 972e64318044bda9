# @package _global_
# `make demo`: a small but real comparison of every algorithm, about 10 minutes on 2 cores.
experiment: demo
data:
  d0_samples: 1200
train:
  epochs: 20
loop:
  iterations: 4
  queries_per_iteration: 160
  validation_samples: 400
  retrain_epochs: 4
  max_rollout_steps: 16000
  test_tracks: [test1, test2, test3]
eval:
  samples: 1000
algo_presets:
  safedagger:
    detector_labels: 50  # algo.detector=own_drive: 50 of T = 160 (the paper preset: 100 of 320)
  selective:
    detector_labels: 50
