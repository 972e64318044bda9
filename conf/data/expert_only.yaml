# D0 as the paper collects it ("D0 is collected by using pi*"): the expert drives, unperturbed.
# A named variant (`data=expert_only`) of the regime study (docs/results.md); today's default
# perturbs the executed action (conf/data/default.yaml).
defaults:
  - default
  - _self_
steering_noise: 0.0
speed_noise: 0.0
