# DAgger: beta-mixture rollouts; every visited state is labelled.
beta_schedule: linear        # linear: 1 - i/N; exponential: beta_decay ** i; indicator: 0 after D0
beta_decay: 0.5
