"""SafeDAgger (Zhang and Cho 2017): the learner drives; when its safety classifier says unsafe
(Eq. l2_norm_metric: ||pi - pi*|| > tau_safe), the expert takes control and the state is queried.

The safety classifier is the class head of the same network, collapsed to safe versus unsafe:
unsafe iff P(unsafe) = 1 - P(safe) exceeds ``algo.unsafe_threshold`` (0.5). This way SafeDAgger
and Selective SafeDAgger differ only in which unsafe states they query (Algorithm 1's blue lines).
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, Decision, StepView, unsafe_probability
from sdagger_cli.errors import UserInputError


@dataclass
class SafeDaggerParams:
    unsafe_threshold: float = 0.5

    def validate(self) -> None:
        if not 0.0 < self.unsafe_threshold < 1.0:
            raise UserInputError("config: algo.unsafe_threshold must be in (0, 1)")


@register("safedagger")
class SafeDagger(Algorithm):
    Params = SafeDaggerParams

    def decide(self, step: StepView) -> Decision:
        unsafe = unsafe_probability(step.class_probs) > self.params.unsafe_threshold
        return Decision(expert_drives=unsafe, query=unsafe)
