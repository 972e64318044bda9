# Selective SafeDAgger (the paper): two dominant classes by weakness; classes with mean l2 < 1 allowable.
dominant_classes: 2
allowable_l2: 1.0
