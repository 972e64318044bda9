# The random gate (src/sdagger_cli/algorithms/random_gate.py): no parameters of its own;
# loop.query_rate sets its chance under loop.protocol=paper.
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams)
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
