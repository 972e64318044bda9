"""The oracle gate, the ceiling of any detector at this budget: its score is pi_i's true error
at the state, the scaled l2 ||pi(s) - pi*(s)|| of Eq. l2_norm_metric against the expert's
action there, so it queries the states where the learner is truly worst. The expert is
consulted at every state to decide; a call that does not end in a label is counted as
consulted (the row's ``expert_calls``), never as one of the T labels. A gate that asks the
expert at every state cannot be deployed, and its title says so in every table.

It runs under the same loop, budget and hand-over as SafeDAgger (the expert takes over at a
queried state). Under ``loop.protocol=budget`` or ``budget_pool`` the budget-matched gate
(algorithms.budget) ranks its score. Under ``paper`` (and ``calibrated``, which has no own drive
labelled by the expert to calibrate on) it queries the truly unsafe states, l2 > tau_safe:
SafeDAgger's rule with a perfect classifier.
"""

from __future__ import annotations

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.labels import scaled_l2


@register("oracle", title="Oracle gate (not deployable)", rank=24,
          cite="reference: the ceiling of every gate, not deployable")
class OracleGate(Algorithm):
    control_of = "safedagger"  # SafeDAgger's loop and hand-over, another gate
    def gate_score(self, step: StepView, plan: Plan) -> float:
        """pi_i's true scaled l2 at the state (consults the expert)."""
        return float(scaled_l2(step.action, step.expert_action(), self.config.labels))

    def decide(self, step: StepView, plan: Plan) -> Decision:
        unsafe = self.gate_score(step, plan) > self.config.labels.tau_safe
        return Decision(expert_drives=unsafe, query=unsafe)
