"""The two differences the study is about, per iteration: DAgger − BC (the premise: does
interaction repair what D0 lacks?) and Selective SafeDAgger − SafeDAgger (the paper's claim:
does choosing which states to repair help?), as the report's ``paired_iterations`` figure.

Each panel is the train-track eval l2 of pi_i (the iteration rows' ``eval_mean_l2``, the
paper's Fig. 2b quantity) of the first algorithm minus the second's, paired by seed
(report.claims.iteration_differences): its mean and 95% t-interval over the seeds both
have, per iteration 1..N (pi_0 is shared by the algorithms of one seed). Below zero, the
first algorithm is better. The figure reads one regime (one results folder); the README
shows it for each.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from sdagger_cli.report.claims import iteration_differences
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import mean_ci

PAIRS = (("dagger", "bc"), ("selective", "safedagger"))
"""(first, second): each panel shows first − second."""


def paired_differences(runs: dict[str, list[Run]]
                       ) -> dict[tuple[str, str], dict[int, list[float]]]:
    """Per pair of :data:`PAIRS` with a paired value at some iteration 1..N, its per-iteration
    differences (claims.iteration_differences)."""
    found = {(first, second): iteration_differences(runs.get(first, []), runs.get(second, []))
             for first, second in PAIRS}
    return {pair: diffs for pair, diffs in found.items() if diffs}


def drawable_pairs(runs: dict[str, list[Run]]) -> list[tuple[str, str]]:
    """The pairs the figure draws (:func:`paired_differences`)."""
    return list(paired_differences(runs))


def paired_iterations_figure(runs: dict[str, list[Run]]) -> Figure:
    """One panel per drawable pair (:func:`drawable_pairs`; ValueError when there is none):
    the per-iteration difference's mean, with its 95% t-interval where two or more seeds
    pair; the title gives the paired seeds (their range where iterations differ)."""
    pairs = paired_differences(runs)
    if not pairs:
        raise ValueError("no pair of PAIRS has a paired eval_mean_l2 at iterations 1..N")
    fig = Figure(figsize=(4.2 * len(pairs), 3.6), layout="constrained")
    for ax, ((first, second), diffs) in zip(np.atleast_1d(fig.subplots(1, len(pairs))),
                                            pairs.items(), strict=True):
        xs = sorted(diffs)
        stats = [mean_ci(diffs[i]) for i in xs]
        means = np.array([m for m, _, _ in stats])
        ax.plot(xs, means, marker="o", ms=3, color="C0")
        banded = [k for k, (_, h, _) in enumerate(stats) if math.isfinite(h)]
        if banded:
            halves = np.array([stats[k][1] for k in banded])
            ax.fill_between([xs[k] for k in banded], means[banded] - halves,
                            means[banded] + halves, color="C0", alpha=0.2, lw=0)
        counts = sorted({n for _, _, n in stats})
        seeds = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_title(f"{display_name(first)} − {display_name(second)} (n={seeds})",
                     fontsize="medium")
        ax.set_xlabel("iteration i")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    fig.axes[0].set_ylabel("difference in train-track eval l2\n(below 0: the first is better)")
    fig.suptitle("Per iteration, paired by seed (mean and 95% t-interval)", fontsize="medium")
    return fig
