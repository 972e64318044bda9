"""LazyDAgger (Hoque et al. 2021, "LazyDAgger: Reducing Context Switching in Interactive
Imitation Learning"): SafeDAgger with hysteresis, so interventions are fewer and longer.

- Switch to the expert when the learned discrepancy classifier predicts a discrepancy above
  tau_sup: here the class head collapsed to safe versus unsafe, as SafeDAgger's, whose unsafe
  is ||pi - pi*|| > tau_safe (Eq. l2_norm_metric); so tau_sup is tau_safe and the switch is
  P(unsafe) > ``algo.unsafe_threshold`` (0.5: the reference's ``classify(o) < 0.5``).
- Switch back when the actual discrepancy, which the expert's action gives during an
  intervention, falls below tau_auto of tau_sup, both on the squared discrepancy as in the
  reference code: ||pi - pi*||^2 < ``algo.tau_auto`` * tau_safe^2 (tau_auto = 0.25, the
  reference's default, so ||pi - pi*|| < 0.25 in the l2 metric's units).
- Every state the expert drives is labelled (a query); the hand-back state too, as in the
  reference, where it executes the clean expert action.
- The discrepancy classifier (the class head) is trained where the reference trains its
  ``pi_safe``: on D0 only (its ``safe_buffer``, never extended), labelled by the current
  policy's discrepancy (``algo.classifier_data=d0``).
- Noise injection (the paper's, after DART) is off: the reference's ``lazy(noise=0.)``, which
  its robosuite script keeps.

Reference: ryanhoque/thriftydagger, ``thrifty/algos/lazydagger.py`` (tau_sup = 0.008 of the
squared action range, tau_auto = 0.25, noise 0, pi_safe on D0). Ours, and every departure as a
named variant (``algo.NAME=VALUE``):
- ``classifier_data=d0`` trains the class head on D0's held-out blocks (train.holdout_split),
  where the reference's safe buffer is all of D0, 70% of which its policy fitted: the project
  labels classes only on data the regression did not fit. ``classifier_data=d0_all`` is the
  reference's exactly; ``classifier_data=held_out`` is our earlier choice, D_i's held-out split
  (the class head then learns the interactive states too).
- ``noise=true`` (variant): the expert executes its action plus Gaussian noise while in
  control, the label staying the clean action; ``noise_std`` (0.5 per action in the l2 metric's
  scaled units: 0.25 deg of steering, 1 m/s of speed) is ours, the reference giving no value.
- The switch is the class head collapsed to safe versus unsafe (tau_sup = tau_safe), as above.
- Policies warm-start (``loop.warm_start``, the project's shared choice), where the reference
  retrains pi and pi_safe from scratch every iteration.
Under ``loop.protocol=calibrated`` the switch threshold is set per iteration, as SafeDAgger's
(base.calibrated_threshold). Under ``loop.protocol=budget`` (algorithms.budget) the switch's
P(unsafe) is the score, SafeDAgger's, whose running threshold replaces tau_sup, and the
hysteresis stays: the expert drives until the hand-back rule, every state labelled and counted
against T (:attr:`Algorithm.budget_interventions`). The row counts ``handbacks``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import LearnerParams, unsafe_threshold_field
from sdagger_cli.algorithms.safedagger import SafeDagger
from sdagger_cli.algorithms.types import Decision, StepView, ThresholdPlan
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import action_scale, scaled_l2, unsafe_probability
from sdagger_cli.learning.train import holdout_split

CLASSIFIER_DATA = ("d0", "d0_all", "held_out")


@dataclass
class LazyDaggerParams(LearnerParams):
    """SafeDAgger's ``unsafe_threshold`` (not its detector's settings: the class head learns
    on ``classifier_data``, as the reference's), and:"""

    unsafe_threshold: float = unsafe_threshold_field()
    """Switch to the expert when P(unsafe) exceeds it (the predicted discrepancy is above
    tau_sup); in (0, 1)."""
    tau_auto: float = ranged(0.25, 0.0, 1.0, lo_open=True)
    """Switch back when ||pi - pi*||^2 < tau_auto * tau_safe^2 (the reference's default); in
    (0, 1]."""
    noise: bool = False
    """Execute the expert's action plus Gaussian noise while it is in control (the reference:
    noise 0; true is our variant)."""
    noise_std: float = ranged(0.5, 0.0, 100.0)
    """The noise's standard deviation per action, in the l2 metric's scaled units (ours); in
    [0, 100]."""
    classifier_data: str = "d0"
    """Where the class head learns: d0, D0's held-out blocks (the reference's D0 only);
    d0_all, all of D0 (the reference's exactly); held_out, D_i's held-out split (ours
    earlier)."""

    def validate(self) -> None:
        check_ranges("algo", self)
        check_choice("algo.classifier_data", self.classifier_data, CLASSIFIER_DATA)
        if self.bootstrap and self.classifier_data != "held_out":
            raise UserInputError(f"config: algo.bootstrap resamples D_i, and the class head "
                                 f"learns on rows of D0 (algo.classifier_data="
                                 f"{self.classifier_data}); bag with classifier_data=held_out")


@dataclass(frozen=True)
class LazyPlan(ThresholdPlan):
    """SafeDAgger's switch threshold on P(unsafe), and the hand-back discrepancy."""

    handback: float
    """Switch back when ||pi - pi*|| is below it (:attr:`LazyDagger.handback_l2`)."""

    def log(self) -> dict:
        return {**super().log(), "handback_threshold": round(self.handback, 6)}


@register("lazydagger", title="LazyDAgger", rank=70, cite="Hoque et al. 2021")
class LazyDagger(SafeDagger):
    """SafeDAgger's switch (its threshold, fixed or calibrated, is set as SafeDAgger sets it),
    with the hand-back and the noise of LazyDAgger."""

    Params = LazyDaggerParams
    rules = ("classifier",)
    budget_interventions = True

    def class_rows(self, n: int):
        """The rows of D_i (of ``n``; D0 is its first ``data.d0_samples``) the class head
        learns from; None: D_i's held-out split (``classifier_data=held_out``)."""
        d0 = min(self.config.data.d0_samples, n)
        if self.params.classifier_data == "d0_all":
            return np.arange(d0)
        if self.params.classifier_data == "d0":
            train = self.config.train
            held = holdout_split(n, train.class_holdout, train.holdout_block)[1]
            return held[held < d0]
        return None

    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> LazyPlan:
        switch = super().begin_iteration(iteration, validation, solo_drive, generator)
        return LazyPlan(switch.threshold, self.handback_l2)

    @property
    def handback_l2(self) -> float:
        """The hand-back discrepancy: sqrt(tau_auto) * tau_safe, in the l2 metric's units."""
        return math.sqrt(self.params.tau_auto) * self.config.labels.tau_safe

    def noisy(self, action: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``action`` plus N(0, noise_std^2) per action in scaled units (steering back to rad,
        speed floored at 0)."""
        noise = rng.normal(0.0, self.params.noise_std, 2) / action_scale(self.config.labels)
        out = np.asarray(action, np.float64) + np.array([math.radians(noise[0]), noise[1]])
        out[1] = max(out[1], 0.0)
        return out

    def decide(self, step: StepView, plan: LazyPlan) -> Decision:
        switch = float(unsafe_probability(step.class_probs)) > plan.threshold
        if not (step.expert_in_control or switch):
            return Decision(expert_drives=False, query=False)
        return self.intervene(step, plan)

    def budget_decision(self, step: StepView, plan: LazyPlan, query: bool) -> Decision:
        """The gate's score is SafeDAgger's P(unsafe) (inherited :meth:`gate_score`). Not
        queried: the learner drives on. Queried, or an intervention in progress: the expert
        drives until the hand-back rule (the hysteresis, kept)."""
        if not query:
            return Decision(expert_drives=False, query=False)
        return self.intervene(step, plan)

    def intervene(self, step: StepView, plan: LazyPlan) -> Decision:
        """The expert drives (noisy with ``algo.noise``) and labels the state; it hands back
        once ||pi - pi*|| is below the hand-back discrepancy."""
        expert = step.expert_action()
        error = float(scaled_l2(step.action, expert, self.config.labels))
        back = error < plan.handback
        executed = None
        if self.params.noise and not back and self.params.noise_std > 0:
            executed = self.noisy(expert, step.rng)
        return Decision(expert_drives=True, query=True, hand_back=back, executed=executed,
                        rule="" if step.expert_in_control else "classifier")
