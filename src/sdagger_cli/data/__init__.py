"""Expert datasets: samples and their Eq. 3cam labels, D0 collection, the append-only store."""
