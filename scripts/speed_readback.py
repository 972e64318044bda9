"""How much of D0's speed label the policy can read back from its own speed profile (issue 37's
causal-confusion measurement): a least-squares fit of the expert's speed label on the past
speed profile (and an intercept), fitted on one half of a D0-sized expert collection and
scored as R^2 on the other half, per seed, for a preset's D0.

    PYTHONPATH=src .venv/bin/python scripts/speed_readback.py \\
        experiment=paper experiment=paper_v2 --seeds 100 101 102

R^2 near 1: the label is (nearly) the car's last speed, so a learner can copy it.
"""

from __future__ import annotations

import argparse

import numpy as np

from sdagger_cli.api import load_config
from sdagger_cli.data.collect import collect_expert_data


def readback_r2(speeds: np.ndarray, labels: np.ndarray) -> float:
    """Held-out R^2 of ``labels`` on ``speeds`` (rows: samples), fitted on the first half."""
    half = len(labels) // 2
    design = np.column_stack([speeds, np.ones(len(labels))])
    coef, *_ = np.linalg.lstsq(design[:half], labels[:half], rcond=None)
    residual = labels[half:] - design[half:] @ coef
    return float(1 - residual.var() / labels[half:].var())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("presets", nargs="+", help="Hydra overrides, one preset each")
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    parser.add_argument("--samples", type=int, default=2800)
    args = parser.parse_args()
    for preset in args.presets:
        config = load_config([preset])
        scores = []
        for seed in args.seeds:
            data = collect_expert_data(config, args.samples, np.random.default_rng(seed))
            scores.append(readback_r2(data.speeds.astype(np.float64),
                                      data.actions[:, 1].astype(np.float64)))
        print(f"{preset}: R^2 " + " ".join(f"{r:.3f}" for r in scores)
              + f" (seeds {' '.join(map(str, args.seeds))}; {args.samples} samples)")


if __name__ == "__main__":
    main()
