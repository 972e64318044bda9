# Root config. Each group below is one typed dataclass in src/sdagger_cli/config.py.
# Override anything from the command line, e.g. `sdagger drive --track test2 expert.v_cruise=12`.
defaults:
  - vehicle: default
  - camera: default
  - expert: paper
  - labels: paper
  - env: default
  - _self_

seed: 0
