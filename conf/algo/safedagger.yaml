# SafeDAgger: the expert takes over (and labels) when P(unsafe) from the class head exceeds the threshold.
unsafe_threshold: null       # null: calibrated before every iteration so query_rate of the validation set is flagged; 0.5 is the fixed rule
query_rate: 0.1
