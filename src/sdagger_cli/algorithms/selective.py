"""Selective SafeDAgger (the paper, Algorithm 1 and section Training).

Before each iteration, the weakness coefficients c_i = N_L2,i / N_i * mu_L2,i (Eq. class_weak)
of the current policy on the pre-collected validation set pick the two most dominant unsafe
classes; unsafe classes with mean l2 below ``algo.allowable_l2`` (1) are allowable. The policy
drives; its 7-way classifier names the class of each state, in the paper's sequential order
(safe if P(unsafe) = 1 - P(safe) <= the threshold, else the likeliest unsafe class):
- a dominant class: the expert takes control and the state is queried;
- safe, or an allowable unsafe class (not dominant): the policy continues;
- any other unsafe class: the expert takes control and the state is queried.
All queries count against the same per-iteration limit T (the paper's "10 batch-size").

The safe/unsafe decision is SafeDAgger's: unsafe when P(unsafe) exceeds
``algo.unsafe_threshold`` (0.5, the paper's P(safe) >= 0.5), so the dominant and allowable rule
is the only difference between the two. Under ``loop.protocol=calibrated`` the threshold is set
before every iteration so that ``loop.query_rate`` of the states pi_i reaches driving alone
would be queried by the rule above (:func:`queryable_scores`); under ``loop.protocol=budget``
that score is what the budget-matched gate ranks (algorithms.budget). Where the class head
learns is ``algo.detector``, as for SafeDAgger (algorithms.detector).

Where the weakness coefficients (and the allowable classes' mean l2) are taken is
``algo.weakness_on``: ``validation``, the paper's pre-collected validation set (the default);
or ``own_drive`` (a named variant, with ``algo.detector=own_drive``), pi_i's own-drive
labels, every drive so far (the set its class head is retrained on), so that the classes the
rule queries are those where the states the learner visits are weak. iterations.csv's
``weakness_*`` columns stay the validation set's; its ``dominant`` and ``allowable`` are what
the plan used.

The classes are maneuver segments (labels.maneuver_class), and the weakness coefficients are
taken over all validation samples of a maneuver, safe or not (evaluate.class_statistics): the
reading the paper's table "Coefficient of weakness" supports, where LS and HS stay near 0
because D0 is biased towards them and their l2 is low.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import unsafe_threshold_field
from sdagger_cli.algorithms.detector import DetectorGated, DetectorParams
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.config.ranges import check_choice, ranged
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import (
    CLASS_NAMES,
    SAFE,
    UNSAFE_CLASS_NAMES,
    likeliest_unsafe_class,
    predicted_class,
    unsafe_probability,
)


@dataclass
class SelectiveParams(DetectorParams):
    dominant_classes: int = ranged(2, 1, len(UNSAFE_CLASS_NAMES))
    """The two largest weakness coefficients are dominant (section Training); in [1, 6]."""
    allowable_l2: float = ranged(1.0, 0.0, 1e6, lo_open=True)
    """Unsafe classes whose mean l2 on the validation set is below it are allowable; in
    (0, 1e6]."""
    unsafe_threshold: float = unsafe_threshold_field()
    """The paper protocol's safe/unsafe rule, SafeDAgger's: unsafe when P(unsafe) exceeds it;
    in (0, 1)."""
    weakness_on: str = "validation"
    """Where the weakness coefficients and the allowable classes' mean l2 are measured:
    validation (the default, the paper's pre-collected validation set) or own_drive (a named
    variant, needs ``algo.detector=own_drive``: pi_i's own-drive labels, every drive so far)."""

    def validate(self) -> None:
        super().validate()
        check_choice("algo.weakness_on", self.weakness_on, WEAKNESS_SOURCES)
        if self.weakness_on == "own_drive" and self.detector != "own_drive":
            raise UserInputError("config: algo.weakness_on=own_drive needs "
                                 "algo.detector=own_drive (the drives it is measured on)")


WEAKNESS_SOURCES = ("validation", "own_drive")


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


@dataclass(frozen=True)
class SelectivePlan(Plan):
    """An iteration's classes (indices into CLASS_NAMES) and its safe/unsafe threshold."""

    dominant: tuple[int, ...]
    """The dominant unsafe classes, largest weakness coefficient first."""
    allowable: tuple[int, ...]
    """The allowable unsafe classes, in the paper's class order."""
    threshold: float
    """Unsafe when P(unsafe) exceeds it."""

    def queried(self, unsafe_class: int) -> bool:
        """Whether a state predicted unsafe with this class is queried: dominant, or not
        allowable."""
        return unsafe_class in self.dominant or unsafe_class not in self.allowable

    def log(self) -> dict:
        return {"dominant": ";".join(CLASS_NAMES[c] for c in self.dominant),
                "allowable": ";".join(CLASS_NAMES[c] for c in self.allowable),
                "threshold": round(self.threshold, 6)}


def queryable_scores(class_probs: np.ndarray, plan: SelectivePlan) -> np.ndarray:
    """``calibrated`` only: P(unsafe) of the states whose likeliest unsafe class ``plan`` would
    query, 0 for the others (never queried). If fewer than ``loop.query_rate`` of the states can
    be queried at all, the threshold comes out 0 and every one that can is."""
    classes = likeliest_unsafe_class(class_probs)
    return np.where([plan.queried(int(c)) for c in classes],
                    unsafe_probability(class_probs), 0.0)


@register("selective", title="Selective SafeDAgger", rank=10, cite="Bicer et al., the paper")
class SelectiveSafeDagger(DetectorGated):
    Params = SelectiveParams

    def planning_report(self, learner, validation: dict) -> dict:
        """Where the weakness coefficients are measured (``algo.weakness_on``): the validation
        set, or pi_i's own-drive labels, every drive so far."""
        if self.params.weakness_on == "own_drive":
            return self.own_drives.report(learner)
        return validation

    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> SelectivePlan:
        dominant, allowable = choose_classes(
            validation["per_class"], self.params.dominant_classes, self.params.allowable_l2
        )
        plan = SelectivePlan(tuple(CLASS_NAMES.index(name) for name in dominant),
                             tuple(CLASS_NAMES.index(name) for name in allowable),
                             self.params.unsafe_threshold)
        return dataclasses.replace(plan, threshold=self.hand_over_threshold(
            self.params.unsafe_threshold,
            lambda: queryable_scores(solo_drive().class_probs, plan)))

    def decide(self, step: StepView, plan: SelectivePlan) -> Decision:
        predicted = predicted_class(step.class_probs, plan.threshold)
        if predicted in plan.dominant:
            return Decision(expert_drives=True, query=True, trigger_class=predicted)
        if predicted == SAFE or predicted in plan.allowable:
            return Decision(expert_drives=False, query=False)
        return Decision(expert_drives=True, query=True, trigger_class=predicted)

    def gate_score(self, step: StepView, plan: SelectivePlan) -> float:
        """Budget-matched: P(unsafe) within the classes the plan queries, 0 elsewhere
        (:func:`queryable_scores`), so only the weak classes compete for T."""
        return float(queryable_scores(step.class_probs[None], plan)[0])

    def budget_decision(self, step: StepView, plan: SelectivePlan, query: bool) -> Decision:
        trigger = int(likeliest_unsafe_class(step.class_probs[None])[0]) if query else -1
        return Decision(expert_drives=query, query=query, trigger_class=trigger)
