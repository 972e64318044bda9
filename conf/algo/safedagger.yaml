# SafeDAgger: the expert takes over (and labels) when P(unsafe) from the class head exceeds the threshold.
unsafe_threshold: 0.5        # the paper protocol's rule; loop.protocol=calibrated sets it per iteration instead
detector: holdout            # where the class head learns: holdout (D_i's held-out split) or own_drive (also the learner's expert-labelled drives, algorithms/detector.py)
detector_labels: 100         # own_drive: expert labels per own drive, charged to the next round's budget
detector_stride: 10          # own_drive: one label in every 10 car-steps of the drive
detector_epochs: 50          # own_drive: epochs of the class head's retraining on the drives
detector_lr: 1.0e-3          # own_drive: its learning rate
detector_network: shared_head  # own_drive: what learns on the drives: shared_head (pi_i's class head) or dedicated (a copy of pi_i's whole network)
members: 1                   # K networks acting as one (algorithms/base.py LearnerParams); 5: the ensemble controls' learner
bootstrap: false             # true: bag the members (a bootstrap resample of D_i each)
