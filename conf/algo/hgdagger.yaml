# HG-DAgger (Kelly et al.): the expert gates on the car's safety margin; what it drives is labelled.
takeover_margin_m: 1.5       # take over when the car's centre is nearer the road edge than this (2 m off the centreline on the 7 m road) ...
takeover_horizon_s: 2.0      # ... or its course reaches the edge within this many seconds
handback_margin_m: 2.5       # hand back once the margin is at least this (within 1 m of the centreline) and the edge is beyond the horizon
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams); 5: the ensemble controls' learner
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
