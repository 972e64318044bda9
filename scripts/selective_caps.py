"""Why does Selective SafeDAgger end rounds on the step cap? Per round of one own_drive run:
the dominant and allowable classes its plan used (from the validation set, the paper's), the
ones the learner's own drives would give (pi_{i-1}'s report on the drives so far, the
``algo.weakness_on=own_drive`` choice), and per class the drive states' count and mean l2.

    PYTHONPATH=src .venv/bin/python scripts/selective_caps.py \
        results/regime/today_own_drive/paper --seed 2 experiment=paper algo.detector=own_drive

Reads the run's records and checkpoints only; prints one line per round.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sdagger_cli.algorithms.selective import choose_classes
from sdagger_cli.config.load import load_config
from sdagger_cli.data.store import Dataset
from sdagger_cli.learning.checkpoint import load_learner
from sdagger_cli.learning.evaluate import torch_threads, validation_report
from sdagger_cli.runs.loop import build_algorithm
from sdagger_cli.runs.records import read_iterations
from sdagger_cli.runs.rundir import RunDir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="the experiment folder (.../paper)")
    parser.add_argument("overrides", nargs="*")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_intermixed_args()
    config = load_config(args.overrides, algo="selective")
    params = build_algorithm(config).params
    run = RunDir.of(args.results, "selective", args.seed)
    rows = read_iterations(run.iterations)
    drives = Dataset(run.detector_data)
    per_drive = len(drives) // len(drives.rounds)
    with torch_threads(config.train.threads):
        for i in range(1, len(rows)):
            learner = load_learner(run.iteration_dir(i - 1), config)
            report = validation_report(learner, drives.samples.take(np.arange(i * per_drive)),
                                       config.labels)
            per_class = report["per_class"]
            dominant, allowable = choose_classes(per_class, params.dominant_classes,
                                                 params.allowable_l2)
            counts = " ".join(f"{name} {c['count']}/{c['mean_l2'] or 0:.2f}"
                              for name, c in per_class.items())
            print(f"round {i:2d} {'capped' if rows[i].capped else 'spent '} "
                  f"{rows[i].queries:4d} queries | plan: dominant {rows[i].dominant}, "
                  f"allowable {rows[i].allowable} | drives: dominant {';'.join(dominant)}, "
                  f"allowable {';'.join(allowable)} | per class n/mean l2: {counts}")


if __name__ == "__main__":
    main()
