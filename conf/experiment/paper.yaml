# @package _global_
# The paper's protocol, version 4 (docs/protocol.md, docs/CHANGELOG.md): D0 of 2800 collected
# by the expert unperturbed ("D0 is collected by using pi*", data=expert_only), 10 x 320
# queries, 10000 evaluation samples per iteration driven by 16 cars (625 steps each, so one
# runaway car does not decide a seed), the three test tracks, and (ours, beyond the paper) the
# stress suite of tracks/README.md. The paper returns "the best pi_i over the validation set"
# (Algorithm 1), so loop.select stays `validation`; `loop.select=last` and `closed_loop` are
# named variants, and every run tests all three (summary.json's selections). The paper does
# not say how its DAgger baseline mixes, so DAgger takes the schedule the regime study
# measured best with Ross et al. 2011's "often best in practice": beta_i = I(i = 0), the
# learner alone after D0 (docs/results.md, "Protocol 3"). Every pi_i is retrained from
# scratch on D_i for train.epochs (loop.warm_start=false, version 4), as the paper's
# Algorithm 1 trains pi_i "on D_i" and as the DART and ThriftyDAgger reference code do; the
# warm start (3 epochs from pi_{i-1}) hid DAgger's repair (docs/results.md, "Retraining from
# scratch"). Protocol 2: `experiment=paper_v2`.
defaults:
  - override /data: expert_only
experiment: paper
data:
  d0_samples: 2800
loop:
  iterations: 10
  warm_start: false
  queries_per_iteration: 320
  test_tracks: [test1, test2, test3]
  stress_tracks: [stress_tight, stress_narrow, stress_chicane, stress_clockwise, stress_mix]
eval:
  samples: 10000
  cars: 16
algo_presets:
  dagger:
    beta_schedule: indicator
  dagger_x5:
    beta_schedule: indicator  # the control takes DAgger's schedule
