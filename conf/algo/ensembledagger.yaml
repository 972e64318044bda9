# EnsembleDAgger: K members; the expert takes over when their doubt exceeds the threshold.
members: 5
doubt_threshold: null        # null: the doubt_quantile of the ensemble's doubt on the validation set
doubt_quantile: 0.5          # recomputed before every iteration
discrepancy: false           # also hand over when ||mean - expert|| > discrepancy_l2 (expert called every step)
discrepancy_l2: 0.5
