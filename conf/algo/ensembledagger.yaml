# EnsembleDAgger: K members; the expert takes over when their doubt exceeds the threshold.
members: 5
doubt_threshold: 0.25        # in the scaled units of the l2 metric (tau_safe = 0.5)
discrepancy: false           # also hand over when ||mean - expert|| > discrepancy_l2 (expert called every step)
discrepancy_l2: 0.5
