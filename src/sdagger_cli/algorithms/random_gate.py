"""The random gate, the null of every gate: each of pi_i's own states is queried with the same
chance, whatever any detector says, and the expert takes over at a queried state, as under
SafeDAgger's rule (the same loop, budget and hand-over). A detector earns its network only by
beating it at the same budget.

Under ``loop.protocol=budget`` or ``budget_pool`` its score is a uniform draw from the round's
stream (``collect``), so the budget-matched gate (algorithms.budget) spends T on states drawn
at random from the ones pi_i reaches. Under ``paper`` and ``calibrated`` a state is queried
with probability ``loop.query_rate``.
"""

from __future__ import annotations

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.types import Decision, Plan, StepView


@register("random", title="Random gate", rank=22, cite="reference: the null of every gate")
class RandomGate(Algorithm):
    control_of = "safedagger"  # SafeDAgger's loop and hand-over, another gate
    def decide(self, step: StepView, plan: Plan) -> Decision:
        query = bool(step.rng.random() < self.config.loop.query_rate)
        return Decision(expert_drives=query, query=query)

    def gate_score(self, step: StepView, plan: Plan) -> float:
        """Budget-matched: a uniform draw in [0, 1)."""
        return float(step.rng.random())
