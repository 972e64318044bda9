# LazyDAgger (Hoque et al.): SafeDAgger's switch with hysteresis; the reference's defaults (no noise, classifier on D0).
unsafe_threshold: 0.5        # switch to the expert when P(unsafe) exceeds it (discrepancy > tau_sup = tau_safe)
tau_auto: 0.25               # switch back when ||pi - pi*||^2 < tau_auto * tau_safe^2 (the reference's default)
noise: false                 # the reference's noise 0; true: our variant, the expert executes its action + Gaussian noise (labels clean)
noise_std: 0.5               # noise=true only: per action, l2-metric units: 0.25 deg steering, 1 m/s speed (ours)
classifier_data: d0          # the class head learns on D0's held-out blocks (the reference: D0 only); d0_all: all of D0; held_out: D_i's held-out split (ours earlier)
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams); 5: the ensemble controls' learner
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
