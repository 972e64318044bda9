"""ThriftyDAgger's rules as pure functions of numbers (algorithms.thriftydagger has the
algorithm and its reference): the thresholds the reference re-estimates after every episode,
beta_r, and the one score that novelty and risk become under a budget-matched gate."""

from __future__ import annotations

import numpy as np

from sdagger_cli.data.samples import Samples
from sdagger_cli.labels import scaled_l2

MIN_ESTIMATES = 25
"""The reference re-estimates its thresholds once more than this many states are in."""


def episode_thresholds(doubts, risks, rate: float, minimum: int = MIN_ESTIMATES):
    """(delta_h, beta_h, eps_r) from the robot-driven states' doubts and Q_risk values, as the
    reference re-estimates them after an episode: ``sorted(doubts)[int((1 - rate) n)]``,
    ``sorted(risks, reverse=True)[int((1 - rate) n)]`` and ``sorted(risks)[int(n / 2)]``;
    beta_h and eps_r None without risks. None while there are ``minimum`` states or fewer."""
    n = len(doubts)
    if n <= minimum:
        return None
    index = int((1 - rate) * n)
    novelty = float(np.sort(np.asarray(doubts, np.float64))[index])
    if risks is None or len(risks) != n:
        return novelty, None, None
    ordered = np.sort(np.asarray(risks, np.float64))
    return novelty, float(ordered[::-1][index]), float(ordered[int(0.5 * n)])


def rank_in(value: float, ordered: np.ndarray) -> float:
    """The rank of ``value`` among ``ordered`` (ascending, non-empty), in [0, 1] and strictly
    increasing in ``value``: each distinct value of ``ordered`` at its mid-rank (the share below
    it plus half the share equal to it), linear between them; beyond the smallest and the
    largest, squeezed into the half-step that remains, so that states beyond every solo state
    still rank apart rather than tie at 1."""
    distinct, first = np.unique(ordered, return_index=True)
    n = len(ordered)
    last = np.append(first[1:], n)
    mid = (first + last) / (2.0 * n)
    spread = float(distinct[-1] - distinct[0]) or 1.0
    if value > distinct[-1]:
        return float(1.0 - (1.0 - mid[-1]) * spread / (spread + value - distinct[-1]))
    if value < distinct[0]:
        return float(mid[0] * spread / (spread + distinct[0] - value))
    return float(np.interp(value, distinct, mid))


def novelty_risk_rank(doubt: float, risk: float | None, doubts: np.ndarray,
                      risks: np.ndarray | None) -> tuple[float, str]:
    """The budget-matched score: max(rank of ``doubt`` among ``doubts``, rank of -``risk``
    among -``risks``), the ranks of :func:`rank_in` over the solo drive; the risk rank only
    with a ``risk`` and ``risks``. With the rule of the larger ("novelty" first on a tie)."""
    novelty = rank_in(doubt, doubts)
    if risk is None or risks is None:
        return novelty, "novelty"
    risky = 1.0 - rank_in(risk, risks)
    return (novelty, "novelty") if novelty >= risky else (risky, "risk")


def mean_squared_discrepancy(learner, samples: Samples, labels) -> float:
    """beta_r: the learner's mean ||pi(s) - pi*(s)||^2 (scaled l2 squared) over ``samples``."""
    if not len(samples):
        return 0.0
    output = learner.predict(samples)
    return float(np.mean(scaled_l2(output.actions, samples.actions, labels) ** 2))
