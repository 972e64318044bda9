# EnsembleDAgger: K members; the expert takes over when their doubt exceeds the threshold.
members: 5
doubt_threshold: null        # null: calibrated before every iteration so query_rate of the validation set is flagged
query_rate: 0.1
discrepancy: false           # also hand over when ||mean - expert|| > discrepancy_l2 (expert called every step)
discrepancy_l2: 0.5
