"""Selective SafeDAgger (the paper, Algorithm 1 and section Training).

Before each iteration, the weakness coefficients c_i = N_L2,i / N_i * mu_L2,i (Eq. class_weak)
of the current policy on the pre-collected validation set pick the two most dominant unsafe
classes; unsafe classes with mean l2 below ``algo.allowable_l2`` (1) are allowable. The policy
drives; its 7-way classifier names the class of each state, in the paper's sequential order
(safe if P(safe) >= 0.5, else the likeliest unsafe class: StepView.predicted_class):
- a dominant class: the expert takes control and the state is queried;
- safe, or an allowable unsafe class (not dominant): the policy continues;
- any other unsafe class: the expert takes control and the state is queried.
All queries count against the same per-iteration limit T (the paper's "10 batch-size").
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, Decision, StepView
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES, SAFE, UNSAFE_CLASS_NAMES


@dataclass
class SelectiveParams:
    dominant_classes: int = 2
    allowable_l2: float = 1.0

    def validate(self) -> None:
        if not 1 <= self.dominant_classes <= len(UNSAFE_CLASS_NAMES):
            raise UserInputError(
                f"config: algo.dominant_classes must be in [1, {len(UNSAFE_CLASS_NAMES)}]"
            )
        if not self.allowable_l2 > 0:
            raise UserInputError("config: algo.allowable_l2 must be positive")


def choose_classes(per_class: dict, dominant_count: int, allowable_l2: float):
    """(dominant, allowable) unsafe class names from validation statistics.

    Dominant: the ``dominant_count`` largest weakness coefficients (ties: paper's class order).
    Allowable: unsafe classes whose mean l2 is below ``allowable_l2``.
    """
    ranked = sorted(
        UNSAFE_CLASS_NAMES,
        key=lambda name: (-per_class[name]["weakness"], UNSAFE_CLASS_NAMES.index(name)),
    )
    dominant = ranked[:dominant_count]
    allowable = [
        name for name in UNSAFE_CLASS_NAMES
        if per_class[name]["mean_l2"] is not None and per_class[name]["mean_l2"] < allowable_l2
    ]
    return dominant, allowable


@register("selective")
class SelectiveSafeDagger(Algorithm):
    Params = SelectiveParams

    def begin_iteration(self, iteration, learner, validation, validation_set=None):
        dominant, allowable = choose_classes(
            validation["per_class"], self.params.dominant_classes, self.params.allowable_l2
        )
        self._dominant = {CLASS_NAMES.index(name) for name in dominant}
        self._allowable = {CLASS_NAMES.index(name) for name in allowable}
        return {"dominant": ";".join(dominant), "allowable": ";".join(allowable)}

    def decide(self, step: StepView) -> Decision:
        predicted = step.predicted_class
        if predicted in self._dominant:
            return Decision(expert_drives=True, query=True, trigger_class=predicted)
        if predicted == SAFE or predicted in self._allowable:
            return Decision(expert_drives=False, query=False)
        return Decision(expert_drives=True, query=True, trigger_class=predicted)
