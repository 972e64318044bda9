# BC: behaviour cloning, the baseline without interaction (algorithms/bc.py); T expert-driven samples per iteration.
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams); 5 is the control "BC x5"
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
