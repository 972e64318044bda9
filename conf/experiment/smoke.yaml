# @package _global_
# Tiny, for CI: every algorithm, compare and report in well under 2 minutes.
experiment: smoke
data:
  d0_samples: 240
  episode_steps: 120
model:
  conv_channels: [4, 8]
  conv_kernels: [[7, 11], [5, 5]]
  conv_strides: [[4, 8], [2, 2]]
  visual_fc: [8]
  lstm_hidden: 4
  speed_fc: [4]
  head_fc: 8
train:
  epochs: 2
  class_epochs: 2
  holdout_block: 20
  member_workers: 1  # members this tiny train in well under a second: no worker processes
loop:
  iterations: 2
  queries_per_iteration: 16
  validation_samples: 60
  retrain_epochs: 1
  max_rollout_steps: 400
  calibration_steps: 100
  test_tracks: [test1]
eval:
  samples: 100
  cars: 4
algo_presets:
  ensembledagger:
    members: 3  # the paper presets' K = 5 trains and runs 5/3 as many networks
  bc_x5:
    members: 3  # the controls take the ensembles' K
  dagger_x5:
    members: 3
  thriftydagger:
    members: 3
    risk_updates: 250  # Q_risk's 12 500 updates per iteration would take 9/10 of the smoke grid
  safedagger:
    detector_labels: 6  # algo.detector=own_drive: 6 of T = 16 (the paper preset: 100 of 320)
  selective:
    detector_labels: 6
