"""SafeDAgger (Zhang and Cho 2017): the learner drives; when its safety classifier says unsafe
(Eq. l2_norm_metric: ||pi - pi*|| > tau_safe), the expert takes control and the state is queried.

The safety classifier is the class head of the same network, collapsed to safe versus unsafe:
unsafe iff P(unsafe) = 1 - P(safe) exceeds a threshold. This way SafeDAgger and Selective
SafeDAgger differ only in which unsafe states they query (Algorithm 1's blue lines).

The threshold is ``algo.unsafe_threshold`` or, when that is null (the default), calibrated
before every iteration so that ``algo.query_rate`` of the states pi_i reaches driving alone
would be flagged (base.calibrated_threshold). A fixed 0.5 stops firing once pi_i is good, and
the iteration then runs out of road long before it has spent its T queries.
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import (
    Algorithm,
    Decision,
    StepView,
    calibrated_threshold,
    check_query_rate,
    unsafe_probability,
)
from sdagger_cli.errors import UserInputError


@dataclass
class SafeDaggerParams:
    unsafe_threshold: float | None = None
    query_rate: float = 0.1

    def validate(self) -> None:
        if self.unsafe_threshold is not None and not 0.0 < self.unsafe_threshold < 1.0:
            raise UserInputError("config: algo.unsafe_threshold must be in (0, 1) (or null)")
        check_query_rate(self.query_rate)


@register("safedagger")
class SafeDagger(Algorithm):
    Params = SafeDaggerParams

    def begin_iteration(self, iteration, learner, validation, own_drive=None):
        self._threshold = self.params.unsafe_threshold
        if self._threshold is None:
            probs = own_drive().class_probs
            self._threshold = calibrated_threshold(unsafe_probability(probs),
                                                   self.params.query_rate)
        return {"threshold": round(self._threshold, 6)}

    def decide(self, step: StepView) -> Decision:
        unsafe = float(unsafe_probability(step.class_probs)) > self._threshold
        return Decision(expert_drives=unsafe, query=unsafe)
