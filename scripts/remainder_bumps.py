"""Validation l2 at each iteration i over the mean of its two neighbours, averaged over the
finished runs of each glob of iterations.csv files (docs/results.md, "The remainder batch"):
a bump at the iterations whose fitted samples are 32k + 4 (3, 8 and 10 at paper scale) is
the last update of every epoch taken on 4 samples (train.last_batch=keep).

    python3 scripts/remainder_bumps.py 'results/regime/off/paper/*/seed_*/iterations.csv' \\
        'results/paper/*/seed_*/iterations.csv' \\
        'results/regime3/[lie]*/paper/*/seed_*/iterations.csv'
"""

from __future__ import annotations

import csv
import glob
import statistics
import sys


def bumps(files: list[str], iterations: int = 10) -> tuple[int, dict[int, float]]:
    """(runs with all ``iterations`` + 1 rows, {i: mean over runs of v_i / mean(v_i-1, v_i+1)})."""
    ratios: dict[int, list[float]] = {i: [] for i in range(1, iterations)}
    runs = 0
    for path in files:
        with open(path, newline="") as handle:
            values = [float(row["val_mean_l2"]) for row in csv.DictReader(handle)]
        if len(values) < iterations + 1:
            continue
        runs += 1
        for i in ratios:
            ratios[i].append(values[i] / ((values[i - 1] + values[i + 1]) / 2))
    return runs, {i: statistics.fmean(r) for i, r in ratios.items() if r}


if __name__ == "__main__":
    for pattern in sys.argv[1:]:
        runs, means = bumps(sorted(glob.glob(pattern)))
        print(f"{pattern}: {runs} runs; " + " ".join(f"{i}:{m:.2f}" for i, m in means.items()))
