# ThriftyDAgger (Hoque et al.): a bagged ensemble; novelty (variance) or risk (Q_risk) gates, thresholds re-estimated after every episode.
members: 5                   # num_nets
target_rate: 0.01            # alpha_h, the reference's --targetrate; loop.protocol=calibrated uses loop.query_rate
episode_steps: 100           # an episode: one car until it leaves the road or 100 steps (10 s); thresholds re-estimated after each
bootstrap: true              # bag the members (a bootstrap resample of D_i each); false: our earlier unbagged variant
risk_target: bellman         # bellman: the reference's Q-learning; horizon: a classifier of "on the road for risk_horizon steps" (variant)
gamma: 0.9999                # the Bellman backups' discount (the reference's)
risk_updates: 12500          # Q_risk updates per iteration (bc_epochs x grad_steps x 5)
risk_batch: 50               # transitions per update (batch_size // 2)
risk_positive_share: 0.1     # least share of a batch rewarded (bellman) or failed (horizon): pos_fraction
risk_buffer: 30000           # Q_risk's transitions kept, oldest dropped first (replay_size; ~45 KB each)
risk_hidden: 256             # Q_risk's MLP hidden width (hidden_sizes 256, 256)
risk_horizon: 30             # risk_target=horizon only: H steps (3 s)
