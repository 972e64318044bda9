# The oracle gate (src/sdagger_cli/algorithms/oracle_gate.py), not deployable: no parameters
# of its own; labels.tau_safe is its threshold under loop.protocol=paper.
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams)
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
