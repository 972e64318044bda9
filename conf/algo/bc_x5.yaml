# BC x5 (a control, algorithms/controls.py): behaviour cloning whose learner is five networks acting as one, no gate.
members: 5                   # K, as EnsembleDAgger's and ThriftyDAgger's
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each), as ThriftyDAgger's
