"""SafeDAgger (Zhang and Cho 2017): the learner drives; when its safety classifier says unsafe
(Eq. l2_norm_metric: ||pi - pi*|| > tau_safe), the expert takes control and the state is queried.

The safety classifier is the class head of the same network, collapsed to safe versus unsafe:
unsafe iff P(unsafe) = 1 - P(safe) exceeds ``algo.unsafe_threshold`` (0.5, the paper's
P(safe) >= 0.5 for safe). This way SafeDAgger and Selective SafeDAgger differ only in which
unsafe states they query (Algorithm 1's blue lines). Under ``loop.protocol=calibrated`` the
threshold is instead set before every iteration so that ``loop.query_rate`` of the states pi_i
reaches driving alone would be flagged (base.calibrated_threshold); under
``loop.protocol=budget`` P(unsafe) is the score that the budget-matched gate ranks
(algorithms.budget). Where the class head learns is ``algo.detector`` (algorithms.detector).
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import unsafe_threshold_field
from sdagger_cli.algorithms.detector import DetectorGated, DetectorParams
from sdagger_cli.algorithms.types import Decision, StepView, ThresholdPlan
from sdagger_cli.labels import unsafe_probability


@dataclass
class SafeDaggerParams(DetectorParams):
    unsafe_threshold: float = unsafe_threshold_field()
    """The paper protocol's rule: unsafe when P(unsafe) exceeds it; in (0, 1)."""


@register("safedagger", title="SafeDAgger", rank=20, cite="Zhang and Cho 2017")
class SafeDagger(DetectorGated):
    Params = SafeDaggerParams

    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> ThresholdPlan:
        return ThresholdPlan(self.hand_over_threshold(
            self.params.unsafe_threshold, lambda: unsafe_probability(solo_drive().class_probs)))

    def decide(self, step: StepView, plan: ThresholdPlan) -> Decision:
        unsafe = float(unsafe_probability(step.class_probs)) > plan.threshold
        return Decision(expert_drives=unsafe, query=unsafe)

    def gate_score(self, step: StepView, plan: ThresholdPlan) -> float:
        """Budget-matched: the safety classifier's P(unsafe)."""
        return float(unsafe_probability(step.class_probs))
