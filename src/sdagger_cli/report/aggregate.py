"""Test-track l2 aggregated over seeds and tracks: the interquartile mean (IQM) with a 95%
stratified-bootstrap interval, as Agarwal et al. (2021, "Deep RL at the Edge of the
Statistical Precipice") recommend for few runs.

The scores of one algorithm are its returned policy's mean l2 on each unseen test track, one
per (seed, track), **normalised** before they are pooled, as rliable does: each is divided by
the same seed's BC score on the same track (``REFERENCE``), so 1 is BC's level on every track
and a hard track weighs no more than an easy one (raw l2 pooled over the three test tracks
would be dominated by the track with the largest l2). Without BC runs the scores stay raw,
and the table says so. The IQM is the mean of the middle 50% of all of them
(``scipy.stats.trim_mean(x, 0.25)``). The interval is the percentile bootstrap of
``scipy.stats.bootstrap`` with one sample per track, which resamples seeds within each track
independently: rliable's stratified bootstrap. rliable itself is not used because its
release pins ``arch<8``, and arch 7 does not import under pandas 3. The bootstrap generator
is fixed (``BOOTSTRAP_SEED``), so the table is byte-identical for identical records.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as scipy_stats

from sdagger_cli.report.fmt import fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run, tested_tracks
from sdagger_cli.report.stats import NAN, best
from sdagger_cli.report.table import Table, frame

MIN_SEEDS = 3
"""Fewest seeds per track for an interval: below it a track has at most 3 distinct resamples
and the percentile interval is far too narrow (the t-interval of 2 seeds is 12.7 s/sqrt 2)."""
BOOTSTRAP_SEED = 20211022
"""The bootstrap's generator seed (fixed: the same records give the same interval)."""
RESAMPLES = 10000
REFERENCE = "bc"
"""The algorithm whose same-seed, same-track score normalises every score (module doc)."""


def track_scores(runs: list[Run], reference: list[Run] | None = None) -> dict[str, np.ndarray]:
    """Per test track, the finite test l2 of every seed, in seed order; with ``reference``
    runs, each divided by the reference's score of the same seed and track (a seed or track
    the reference lacks, or where it scored 0, drops out)."""
    tracks = tested_tracks(runs)
    base = {run.seed: run.summary["test_mean_l2"] for run in reference or []}
    scores = {}
    for track in tracks:
        values = []
        for run in runs:
            value = float(run.summary["test_mean_l2"].get(track, NAN))
            if reference is not None:
                denominator = float(base.get(run.seed, {}).get(track, NAN))
                value = value / denominator if denominator > 0 else NAN
            values.append(value)
        scores[track] = np.array([v for v in values if math.isfinite(v)])
    return {track: v for track, v in scores.items() if v.size}


def iqm(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    """The interquartile mean of all samples together (along ``axis``)."""
    return scipy_stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def iqm_interval(scores: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(IQM, low, high): the 95% stratified percentile-bootstrap interval (module doc); the
    bounds are NaN unless every track has at least MIN_SEEDS seeds."""
    samples = list(scores.values())
    point = float(iqm(*samples)) if samples else NAN
    if not samples or min(s.size for s in samples) < MIN_SEEDS:
        return point, NAN, NAN
    result = scipy_stats.bootstrap(samples, iqm, n_resamples=RESAMPLES, method="percentile",
                                   vectorized=True, rng=np.random.default_rng(BOOTSTRAP_SEED))
    return point, float(result.confidence_interval.low), float(result.confidence_interval.high)


def aggregate_table(runs: dict[str, list[Run]]) -> Table:
    """Per algorithm: IQM of its (seed, track) test l2, normalised by the same seed's BC
    where BC ran, with its 95% interval, and the plain mean of the raw l2 (module doc)."""
    reference = runs.get(REFERENCE)
    algos = [a for a in runs if track_scores(runs[a])]
    measure = "IQM l2 / BC" if reference else "IQM test l2"
    header = ["Algorithm", "seeds", "scores", measure, "95% interval", "mean test l2"]
    csv_header = ["algo", "seeds", "scores", "iqm", "iqm_low", "iqm_high", "mean"]
    shown, data, values, ns = [], [], [], []
    for algo in algos:
        raw = np.concatenate(list(track_scores(runs[algo]).values()))
        scores = track_scores(runs[algo], reference)
        if algo == REFERENCE or not scores:  # the reference is 1 by construction
            point, low, high = (1.0 if scores else NAN), NAN, NAN
        else:
            point, low, high = iqm_interval(scores)
        count = str(sum(v.size for v in scores.values()))
        seeds = str(len(runs[algo]))
        interval = f"[{fmt_float(low, 4)}, {fmt_float(high, 4)}]" if math.isfinite(low) else ""
        shown.append([display_name(algo), seeds, count, fmt_float(point, 4), interval,
                      fmt_float(float(raw.mean()), 4)])
        data.append([algo, seeds, count, fmt_float(point, 4), fmt_float(low, 4),
                     fmt_float(high, 4), fmt_float(float(raw.mean()), 4)])
        values.append(point)
        ns.append(len(runs[algo]))
    bold = np.array([[False, False, False, win, False, False]
                     for win in best(values, ns)], bool)
    scale = ("each divided by the same seed's BC score on that track (1: BC's level; the "
             "tracks weigh alike), " if reference else
             "raw (no BC runs to normalise by, so a hard track weighs more), ")
    notes = [
        "Test-track l2 of the returned policy, one score per (seed, unseen test track), "
        + scale + "aggregated per algorithm: the interquartile mean (mean of the middle 50%) "
        "with its 95% stratified-bootstrap percentile interval (seeds resampled within each "
        f"track, {RESAMPLES} resamples, scipy.stats; as rliable computes it), and the plain "
        "mean of the raw l2. Lowest IQM in bold among the algorithms with the most seeds "
        f"(never a one-seed IQM; stats.best). No interval below {MIN_SEEDS} seeds, where a "
        "bootstrap has too few distinct resamples, nor for BC, the reference. Unpaired "
        "across algorithms: the paired differences are in paired_table.",
    ]
    title = ("Test-track l2 aggregated over seeds and tracks (IQM, normalised by BC)"
             if reference else "Test-track l2 aggregated over seeds and tracks (IQM)")
    return Table("aggregate_table", title, notes, frame(header, shown), frame(csv_header, data),
                 bold=bold if values else None)
