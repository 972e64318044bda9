# DAgger: beta-mixture rollouts; every visited state is labelled.
beta_schedule: linear        # linear: beta_i = 1 - i/N; exponential: beta_i = beta_decay ** i
beta_decay: 0.5
