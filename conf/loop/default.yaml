# Algorithm 1's loop, the same for every algorithm (src/sdagger_cli/experiment.py).
algo: selective              # set by `sdagger run --algo NAME`
iterations: 10               # N
queries_per_iteration: 320   # T: 10 batches of 32
validation_samples: 1000     # the pre-collected expert set for weakness coefficients and "best pi_i"
test_tracks: [test1, test2, test3]
warm_start: true             # retrain pi_i from pi_{i-1} for retrain_epochs instead of from scratch
retrain_epochs: 3            # warm-started epochs over D_i per iteration (pi_0 gets train.epochs)
max_rollout_steps: 20000     # per iteration, car-steps of all cars: a cap so a policy that is never unsafe cannot loop forever
rollout_cars: 4              # cars driving side by side in the aggregation rollouts (one batched inference per step)
calibration_steps: 1000      # car-steps pi_i drives alone before an iteration, to calibrate the hand-over thresholds
query_cameras: [front]       # a query labels one state: one front-camera sample
