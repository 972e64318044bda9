# DAgger: beta-mixture rollouts; every visited state is labelled.
beta_schedule: linear        # linear: 1 - i/N; exponential: beta_decay ** i; indicator: 0 after D0
beta_decay: 0.5
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams); 5: the ensemble controls' learner
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
