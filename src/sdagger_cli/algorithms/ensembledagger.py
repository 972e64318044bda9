"""EnsembleDAgger (Menda et al. 2019, Algorithm 4): K policies; their mean drives while the
novice passes both of its rules, and the expert drives otherwise:
- doubt: the members' action variance, sigma^2 <= chi (``algo.doubt_threshold``);
- discrepancy: ||mean - pi*|| <= tau (``algo.discrepancy_l2``), which calls the expert at
  every step.
As in their Algorithm 1 (D_i = {o_t, pi*(o_t) | t in 1:T}), every visited state is labelled
(``algo.query_states=visited``), so each labelled state counts against the budget T.

Units: actions are compared in the scaled units of the l2 metric (labels.action_scale, where
tau_safe = 0.5), which take the place of HalfCheetah's [-1, 1] actions; doubt is the variance
averaged over the two actions (as ThriftyDAgger's ``variance()``: the paper does not say how it
reduces over action dimensions). The defaults chi = 0.05, tau = 0.5 are the pair Menda et al.
single out on HalfCheetah. The ensemble is the learner every algorithm can take
(algorithms.base.LearnerParams, ``algo.members``): member 0 is the shared pi_0, the others are
trained from their own initialisations on the same D0, unbagged (``algo.bootstrap=false``).
"DAgger x5" (algorithms.controls) is the same learner without the gate.

Under ``loop.protocol=calibrated`` (our variant) the rule is the earlier one: doubt alone, its
threshold set before every iteration so that ``loop.query_rate`` of the states the ensemble
reaches driving alone would be flagged, and only the hand-over states queried.
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, LearnerParams
from sdagger_cli.algorithms.types import Decision, StepView, ThresholdPlan
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged
from sdagger_cli.labels import scaled_l2

QUERY_STATES = ("visited", "handover")


@dataclass
class EnsembleParams(LearnerParams):
    members: int = ranged(5, 2, 64)
    """K, as in Menda et al.'s HalfCheetah ensemble; in [2, 64]."""
    doubt_threshold: float = ranged(0.05, 0.0, 1e6, lo_open=True)
    """chi, in (0, 1e6]: the expert drives when the members' mean action variance (scaled
    units) exceeds it."""
    discrepancy: bool = True
    """Also apply the discrepancy rule (the expert is consulted at every step)."""
    discrepancy_l2: float = ranged(0.5, 0.0, 1e6, lo_open=True)
    """tau, in (0, 1e6]: the expert drives when ||mean - pi*|| (scaled l2, labels.scaled_l2)
    exceeds it."""
    query_states: str = "visited"
    """visited: every visited state is labelled (their Algorithm 1); handover: only the states
    where the expert drives."""

    def validate(self) -> None:
        check_ranges("algo", self)
        check_choice("algo.query_states", self.query_states, QUERY_STATES)


@register("ensembledagger", title="EnsembleDAgger", rank=30, cite="Menda et al. 2019")
class EnsembleDagger(Algorithm):
    Params = EnsembleParams

    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> ThresholdPlan:
        return ThresholdPlan(self.hand_over_threshold(self.params.doubt_threshold,
                                                      lambda: solo_drive().doubt))

    def decide(self, step: StepView, plan: ThresholdPlan) -> Decision:
        hand_over = step.doubt is not None and step.doubt > plan.threshold
        if self.calibrating:
            return Decision(expert_drives=hand_over, query=hand_over)
        if not hand_over and self.params.discrepancy:
            error = float(scaled_l2(step.action, step.expert_action(), self.config.labels))
            hand_over = error > self.params.discrepancy_l2
        query = hand_over or self.params.query_states == "visited"
        return Decision(expert_drives=hand_over, query=query)
