# Selective SafeDAgger (the paper): two dominant classes by weakness; classes with mean l2 < 1 allowable.
dominant_classes: 2
allowable_l2: 1.0
unsafe_threshold: null       # null: calibrated before every iteration so query_rate of the validation set is queried; 0.5 is the paper's P(safe) >= 0.5
query_rate: 0.1
