"""Budget-matched gates (``loop.protocol=budget`` and ``budget_pool``): every interactive round
spends exactly its budget T, and the gate decides only *which* states get the labels.

The paper claims that Selective SafeDAgger does better than SafeDAgger "while limited to the
same number of calls to the expert" (abstract; Algorithm 1 loops ``while k <= T``). Under a
fixed threshold a from-scratch pi_i that its class head seldom flags drives until the step cap
(``loop.max_rollout_steps``) and forfeits most of T, so two gates that spend different shares
of T are not compared at one budget. Under budget matching a gate is its score
(:meth:`Algorithm.gate_score`: P(unsafe) for SafeDAgger, P(unsafe) within the classes the plan
queries for Selective SafeDAgger, a uniform draw for the random gate, pi_i's true error for the
oracle gate), and this module's one mechanism turns any score into T queries a round:

- ``budget`` (:class:`BudgetGate`): the learner drives and the expert takes over at each
  queried state, as under the paper's rule. The threshold is re-estimated at every car-step
  from the scores seen so far in the round: their (1 - r) quantile, where r is the remaining
  budget over the remaining car-steps of the round's horizon H = ceil(T /
  ``loop.query_rate``) (config.schema.round_horizon). A state is queried when its score
  exceeds it. Once no more car-steps remain than labels, every state is queried: a *fill*,
  counted in the row's ``budget_filled``. So the round spends T within H car-steps. Under
  ``loop.budget_fill=top`` (our variant) no state is forced: the round drives all H car-steps,
  and after the drive the highest-scoring of its states that were not queried are labelled to
  complete T, as ``budget_pool`` labels its states (the expert never drove them; they count
  in ``budget_filled``), so that the gate's score chooses every label.
  An algorithm whose expert, once in control, drives until its own hand-back rule
  (:attr:`Algorithm.budget_interventions`: HG-, Lazy- and ThriftyDAgger) has every state of
  the intervention labelled and counted against T (:meth:`BudgetGate.take`), as its reference
  labels them; those states are not scored, so no forced score enters the quantile. The
  quantile's rate then allows for the labels an intervention costs: with L the labels per
  started intervention so far in the round (1 before any), a share r = B / (L (S - B) + B) of
  the offered states starts one, B the remaining labels and S the remaining car-steps, the rate
  at which O offers and their r O (L - 1) forced steps fill S car-steps with B labels (r = B /
  S when every intervention is one step, as SafeDAgger's).
- ``budget_pool`` (algorithms.rollout's pool collection): pi_i drives H car-steps alone, the
  expert never drives, and afterwards the T highest-scoring states it visited are labelled
  (ties: the earlier state first).

The row records the labels spent (``queries``), the car-steps driven (``rollout_steps``), the
fills (``budget_filled``, 0 under ``budget_pool``) and the last threshold (``budget_threshold``:
the one in force at the round's last unforced decision; under ``budget_pool`` the T-th highest
score).
"""

from __future__ import annotations

import bisect
import math

BUDGET_PROTOCOLS = ("budget", "budget_pool")
"""The values of ``loop.protocol`` under which every gated round spends T."""


def quantile(ordered: list[float], q: float) -> float:
    """The q-quantile of ``ordered`` (ascending, non-empty), linearly interpolated between
    order statistics as numpy's default ``np.quantile``."""
    position = q * (len(ordered) - 1)
    low = math.floor(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (position - low) * (ordered[high] - ordered[low])


class BudgetGate:
    """``loop.protocol=budget``'s rule for one round (module docstring): :meth:`offer` each
    state's score in the order the rollout decides them, it answers whether to query it;
    :meth:`take` each car-step of an intervention in progress instead."""

    def __init__(self, budget: int, horizon: int, tail_fill: bool = True):
        self.tail_fill = tail_fill
        """``loop.budget_fill=tail``: query every state once no more car-steps remain than
        labels; False (``top``): never, the rollout fills after the drive (:meth:`filled_by`)."""
        self.remaining_budget = budget
        self.remaining_steps = horizon
        self.seen: list[float] = []
        """The round's scores so far, ascending."""
        self.filled = 0
        """States queried because no more car-steps remained than labels."""
        self.started = 0
        """Offered states queried (interventions started), fills included."""
        self.forced = 0
        """States labelled because an intervention was in progress (:meth:`take`)."""
        self.threshold: float | None = None
        """The threshold of the last unforced decision."""

    def offer(self, score: float) -> bool:
        """Whether the state of ``score`` is queried (each call is one car-step)."""
        score = float(score)
        bisect.insort(self.seen, score)
        if self.remaining_budget <= 0:
            query = False
        elif self.tail_fill and self.remaining_steps <= self.remaining_budget:
            query = True
            self.filled += 1
        else:
            self.threshold = quantile(self.seen, 1.0 - self.rate())
            query = score > self.threshold
        self.remaining_steps -= 1
        self.remaining_budget -= query
        self.started += query
        return query

    def filled_by(self, count: int) -> None:
        """``top``: ``count`` labels the rollout chose after the drive, counted as fills."""
        self.filled += count
        self.remaining_budget -= count

    def rate(self) -> float:
        """The share of offered states to query now (module docstring): r = B / (L (S - B)
        + B), L the labels per started intervention so far; B / S while L is 1."""
        per_start = (self.started + self.forced) / self.started if self.started else 1.0
        spare = self.remaining_steps - self.remaining_budget
        if spare <= 0:  # only without the tail fill: every state is wanted, and still too few
            return 1.0
        return self.remaining_budget / (per_start * spare + self.remaining_budget)

    def take(self) -> bool:
        """A car-step of an intervention in progress: labelled, counted against the budget,
        and not scored (so no forced score enters the quantile). False once the budget is
        spent (the rollout ends the round at T first)."""
        query = self.remaining_budget > 0
        self.remaining_steps -= 1
        self.remaining_budget -= query
        self.forced += query
        return query


def pool_choice(scores: list[float], budget: int) -> list[int]:
    """``budget_pool``: the indices (in driving order) of the ``budget`` highest ``scores``,
    the earlier state first among equal scores."""
    ranked = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    return sorted(ranked[:budget])
