"""Means over seeds, their two-sided Student-t intervals, the one-sided t-test and Holm's
correction the claims use, and the report's one rule for which mean is bold (:func:`best`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from scipy import stats

NAN = float("nan")


def _finite(values: Iterable[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def mean_ci(values: Iterable[float | None],
            confidence: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of the two-sided t-interval, n) over the finite values.

    The half-width is t_{(1+confidence)/2, n-1} * s / sqrt(n) with the sample standard
    deviation s; it is NaN for n < 2, and the mean is NaN for n = 0. NaN and None values
    are left out (a seed without that number).
    """
    finite = _finite(values)
    n = len(finite)
    if n == 0:
        return NAN, NAN, 0
    mean = math.fsum(finite) / n
    if n < 2:
        return mean, NAN, n
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in finite) / (n - 1))
    quantile = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1))
    return mean, quantile * std / math.sqrt(n), n


def mean(values: Iterable[float | None]) -> float:
    """The mean of the finite values; NaN when there are none."""
    return mean_ci(values)[0]


def interval_side(mean: float, half: float, n: int) -> int:
    """+1 when the interval mean ± half lies above zero, -1 below, 0 when it holds zero or is
    undefined (n = 0, one seed, NaN)."""
    if not n or not math.isfinite(mean) or not math.isfinite(half):
        return 0
    if mean - half > 0:
        return 1
    if mean + half < 0:
        return -1
    return 0


def inconclusive(n: int) -> str:
    return f"inconclusive at {n} seed{'s' if n != 1 else ''}"


def best(means: Sequence[float], ns: Sequence[int], lower: bool = True) -> list[bool]:
    """The report's one rule for "best in bold": which of ``means`` (each over ``ns[k]``
    seeds) to bold. Only the finite means with the most seeds any of them has compete, and
    only when that is at least 2 seeds and at least two compete: a one-seed mean is never
    bold, nor a mean with fewer seeds than another's. Among them the lowest (``lower``) or
    highest wins, ties all bold; none when they are all equal (nothing to single out)."""
    finite = [k for k, m in enumerate(means) if math.isfinite(m)]
    most = max((ns[k] for k in finite), default=0)
    rivals = [k for k in finite if ns[k] == most]
    values = {means[k] for k in rivals}
    if most < 2 or len(rivals) < 2 or len(values) == 1:
        return [False] * len(means)
    winner = min(values) if lower else max(values)
    return [k in rivals and means[k] == winner for k in range(len(means))]


def one_sided_p(differences: Sequence[float], side: int) -> float:
    """p of the one-sample t-test of ``differences`` against 0 with the alternative "mean
    above 0" (``side`` = +1) or "below 0" (-1); NaN below 2 values. Differences equal up to
    rounding (no spread) give 0 when their mean lies on ``side``, else 1, as the zero-width
    interval of :func:`mean_ci` does."""
    d = [float(v) for v in differences]
    if len(d) < 2:
        return NAN
    centre = math.fsum(d) / len(d)
    if max(d) - min(d) <= 1e-9 * max(abs(v) for v in d):
        return 0.0 if centre * side > 0 else 1.0
    std = math.sqrt(math.fsum((v - centre) ** 2 for v in d) / (len(d) - 1))
    t = centre / (std / math.sqrt(len(d)))  # scipy.stats.ttest_1samp's, without its overhead
    return float(stats.t.sf(t * side, len(d) - 1))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error control over the finite ones; a
    NaN stays NaN): the k-th smallest of m becomes max over j <= k of (m - j + 1) p_(j),
    capped at 1."""
    finite = sorted((p, k) for k, p in enumerate(pvalues) if math.isfinite(p))
    m, running = len(finite), 0.0
    adjusted = [NAN] * len(pvalues)
    for rank, (p, k) in enumerate(finite):
        running = max(running, min(1.0, (m - rank) * p))
        adjusted[k] = running
    return adjusted
