# Algorithm 1's loop, the same for every algorithm (src/sdagger_cli/runs/loop.py).
algo: selective              # set by `sdagger run --algo NAME`
iterations: 10               # N
queries_per_iteration: 320   # T: 10 batches of 32
validation_samples: 1000     # the pre-collected expert set for weakness coefficients and "best pi_i"
test_tracks: [test1, test2, test3]   # the paper's unseen tracks
stress_tracks: []            # ours: harder unseen tracks (tracks/README.md); the paper preset lists them
stress_samples: 8000         # steps on each stress track, all cars: ~1.5-2 laps per car
select: validation           # which pi_i is tested: validation | closed_loop (train track) | last (runs/select.py)
warm_start: true             # retrain pi_i from pi_{i-1} for retrain_epochs instead of from scratch
retrain_epochs: 3            # warm-started epochs over D_i per iteration (pi_0 gets train.epochs)
max_rollout_steps: 32000     # per iteration, car-steps of all cars: a guard (10x what calibrated needs); an iteration ending on it is logged as capped
rollout_cars: 4              # cars driving side by side in the aggregation rollouts (one batched inference per step)
protocol: paper              # paper: each algorithm's fixed hand-over rule (P(unsafe) > 0.5, ...); calibrated, budget, budget_pool: our variants (docs/protocol.md)
budget_fill: tail            # budget: tail (every state once no more car-steps remain than labels) or top (the round's highest-scoring unqueried states, labelled after the drive)
query_rate: 0.1              # calibrated: the share of pi_i's own states its threshold would query; budget, budget_pool: T over a round's car-steps
calibration_steps: 1000      # calibrated only: car-steps pi_i drives alone before an iteration, to set the threshold
query_cameras: [front]       # a query labels one state: one front-camera sample
