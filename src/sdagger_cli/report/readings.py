"""The readings of the claims table (report.claims): a claim's verdict from per-seed
differences, and the interval that verdict reads.

- :func:`single`: one difference, its 95% Student-t interval;
- :func:`every`: every one of several comparisons on the claim's side (intersection-union for
  "supported", Holm's step-down for "not supported");
- :func:`any_of`: at least one of several comparisons, Holm's step-down within them;
- :func:`holm_step_levels`: a family read by the paired table's rule (report.paired).

The interval a reading prints is the one its verdict reads: 95% for one comparison, and at a
Holm step with k comparisons left 1 - 5%/k (:func:`holm_level`), so "supported" always prints
an interval that excludes zero on the claim's side.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from sdagger_cli.report.paired import Paired
from sdagger_cli.report.stats import (
    NAN,
    holm,
    inconclusive,
    interval_side,
    mean_ci,
    one_sided_p,
)

SIDE_LEVEL = 0.025
"""The error allowed on each side: a two-sided 95% interval."""


@dataclass(frozen=True)
class Reading:
    """A claim's verdict and the one comparison the table shows for it: ``mean ± half`` is the
    two-sided interval at ``level`` that the verdict reads, so a verdict of "supported" prints
    an interval that excludes zero on the claim's side."""

    verdict: str
    mean: float
    half: float
    n: int
    """The seeds: for a claim over several comparisons, the fewest any of them has."""
    shown: str = ""
    """Which comparison ``mean ± half`` is, for a claim over several ('' for one)."""
    level: float = 0.95
    """The confidence of the printed interval: 95%, or 1 - 5%/k at step k of Holm's
    step-down over k comparisons left (:func:`holm_level`)."""
    side: int = -1
    """The claim's side: -1, the difference claimed below zero; +1, above."""


def verdict(mean: float, half: float, n: int, supported_when_positive: bool) -> str:
    """The claim's verdict from the interval mean ± half over n seeds (module docstring)."""
    side = interval_side(mean, half, n) * (1 if supported_when_positive else -1)
    return {1: "supported", -1: "not supported"}.get(side, inconclusive(n))


def single(values: Sequence[float], side: int) -> Reading:
    """One per-seed number, claimed above zero (``side`` +1) or below (-1): its 95% interval."""
    mean, half, n = mean_ci(values)
    return Reading(verdict(mean, half, n, side > 0), mean, half, n, side=side)


def every(comparisons: Sequence[Sequence[float]], side: int,
          labels: Sequence[str]) -> Reading:
    """Every comparison (its per-seed paired differences) claimed above zero (``side`` +1) or
    below (-1): the intersection-union test for "supported", Holm's correction for "not
    supported" (module docstring)."""
    stats = [mean_ci(d) for d in comparisons]
    against = holm([one_sided_p(d, -side) for d in comparisons])
    fewest = min((n for _, _, n in stats), default=0)
    if not stats:
        return Reading(inconclusive(0), NAN, NAN, 0, side=side)
    if fewest >= 2 and all(interval_side(*s) == side for s in stats):
        k = min(range(len(stats)), key=lambda j: side * stats[j][0] - stats[j][1])
        return Reading("supported", *stats[k][:2], fewest,
                       f"{labels[k]} (n={stats[k][2]}), the least clear", side=side)
    raw = [one_sided_p(d, -side) for d in comparisons]
    finite = [j for j, p in enumerate(against) if math.isfinite(p)]
    if not finite:
        return Reading(inconclusive(fewest), *stats[0][:2], fewest,
                       f"{labels[0]} (n={stats[0][2]})", side=side)
    k = min(finite, key=lambda j: (raw[j], j))  # Holm's first step: its interval decides
    m = len(finite)
    level = holm_level(m)
    mean, half, n = mean_ci(comparisons[k], confidence=level)
    words = "not supported" if against[k] <= SIDE_LEVEL else inconclusive(fewest)
    of = f" of {len(stats)}" if m < len(stats) else ""
    return Reading(words, mean, half, fewest, f"{labels[k]} (n={n}), Holm over {m}{of}", level,
                   side)


def holm_level(remaining: int) -> float:
    """The two-sided confidence whose interval excludes zero exactly when Holm's step with
    ``remaining`` comparisons left rejects at 2.5% a side: 1 - 5%/remaining."""
    return 1 - 2 * SIDE_LEVEL / remaining


def holm_step_levels(results: Sequence[Paired]) -> list[float]:
    """Per comparison of a family read by Holm's step-down on two-sided p (report.paired), the
    confidence of the interval its verdict reads: 1 - 5%/(m - r) for the comparison of rank r
    (0: the smallest p) among the m with a p; 95% for one without. A verdict there (adjusted p
    below 5%) implies that interval excludes zero."""
    ranked = sorted((r.t_p, j) for j, r in enumerate(results) if math.isfinite(r.t_p))
    levels = [0.95] * len(results)
    for rank, (_, j) in enumerate(ranked):
        levels[j] = holm_level(len(ranked) - rank)
    return levels


def any_of(comparisons: Sequence[Sequence[float]], side: int,
           labels: Sequence[str]) -> Reading:
    """At least one of several comparisons (per-seed paired differences) claimed above zero
    (``side`` +1) or below (-1), the others not against it: "supported" when one is on the
    claim's side after Holm's correction over the comparisons (one-sided p <= 2.5%
    adjusted) and none is on the other side after it; "not supported" when one is on the
    other side and none on the claim's. Null: every comparison has mean zero; each verdict
    then comes out in at most 2.5% of studies. The interval shown is the most decisive
    comparison's at 1 - 5%/m."""
    stats = [mean_ci(d) for d in comparisons]
    fewest = min((n for _, _, n in stats), default=0)
    if not stats:
        return Reading(inconclusive(0), NAN, NAN, 0, side=side)
    m = len(comparisons)
    raw_toward = [one_sided_p(d, side) for d in comparisons]
    raw_against = [one_sided_p(d, -side) for d in comparisons]
    toward, against = holm(raw_toward), holm(raw_against)
    hit = [j for j in range(m) if math.isfinite(toward[j]) and toward[j] <= SIDE_LEVEL]
    miss = [j for j in range(m) if math.isfinite(against[j]) and against[j] <= SIDE_LEVEL]
    # the comparison shown is Holm's first step, the smallest raw p: its interval at
    # 1 - 5%/m excludes zero exactly when that step rejects, and no verdict is had without it
    if hit and not miss:
        words, k = "supported", min(hit, key=lambda j: (raw_toward[j], j))
    elif miss and not hit:
        words, k = "not supported", min(miss, key=lambda j: (raw_against[j], j))
    else:
        words = inconclusive(fewest)
        finite = [j for j in range(m) if math.isfinite(raw_toward[j])]
        k = min(finite, key=lambda j: (raw_toward[j], j)) if finite else 0
    mean, half, n = mean_ci(comparisons[k], confidence=holm_level(m))
    return Reading(words, mean, half, fewest, f"{labels[k]} (n={n}), Holm over {m}",
                   holm_level(m), side)
