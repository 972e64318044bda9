# Root config. Each group below is one typed dataclass in src/sdagger_cli/config/schema.py.
# Override anything from the command line, e.g. `sdagger drive --track test2 expert.v_cruise=12`.
defaults:
  - vehicle: default
  - camera: default
  - expert: paper
  - labels: paper
  - env: default
  - data: default
  - model: default
  - train: default
  - eval: default
  - loop: default
  - _self_
  - experiment: default

seed: 0
logger: none  # the experiment tracker: none or tensorboard (<run>/tb/, the tb extra)
experiment: default
algo: {}     # the parameters of loop.algo, from conf/algo/<name>.yaml
