# SafeDAgger: the expert takes over (and labels) when P(unsafe) from the class head exceeds this.
unsafe_threshold: 0.5
