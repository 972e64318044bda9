# EnsembleDAgger (Menda et al.): K members; the expert drives when their doubt or discrepancy is too large.
members: 5                   # K (algorithms/base.py LearnerParams, the learner every algorithm can take)
bootstrap: false             # true: bag the members, as ThriftyDAgger's
doubt_threshold: 0.05        # chi on the members' mean action variance (scaled l2 units); calibrated per iteration under loop.protocol=calibrated
discrepancy: true            # also the discrepancy rule ||mean - expert|| > discrepancy_l2 (expert called every step)
discrepancy_l2: 0.5          # tau, in the l2 metric's units (tau_safe)
query_states: visited        # visited: label every visited state (their Algorithm 1); handover: only the expert's steps
