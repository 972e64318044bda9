"""DAgger (Ross et al. 2011): roll out the beta-mixture of expert and learner, label every state.

At iteration i the executed action is the expert's with probability beta_i, else the learner's;
every visited state is queried. D0 already plays DAgger's pure-expert first round (i = 0), so:

- ``linear``: beta_i = max(0, 1 - i / N), the paper's reading (protocol 2 and before);
- ``exponential``: beta_i = p ** i, the fast decay Ross et al. (section 3) also name;
- ``indicator``: beta_i = I(i = 0), the learner alone after D0, which Ross et al. report
  "often performs best in practice".
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, LearnerParams
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged

BETA_SCHEDULES = ("linear", "exponential", "indicator")


@dataclass
class DaggerParams(LearnerParams):
    beta_schedule: str = "linear"
    """linear: beta_i = 1 - i/N; exponential: beta_i = beta_decay ** i; indicator: beta_i = 0
    for every i >= 1 (the learner drives alone after D0)."""
    beta_decay: float = ranged(0.5, 0.0, 1.0, hi_open=True)
    """In [0, 1)."""

    def validate(self) -> None:
        check_ranges("algo", self)
        check_choice("algo.beta_schedule", self.beta_schedule, BETA_SCHEDULES)


@dataclass(frozen=True)
class DaggerPlan(Plan):
    beta: float
    """beta_i: the probability that the expert's action is executed at a step."""

    def log(self) -> dict:
        return {"beta": round(self.beta, 6)}


@register("dagger", title="DAgger", rank=40, cite="Ross et al. 2011")
class Dagger(Algorithm):
    Params = DaggerParams

    def beta(self, iteration: int) -> float:
        schedule = self.params.beta_schedule
        if schedule == "linear":
            return max(0.0, 1.0 - iteration / self.config.loop.iterations)
        if schedule == "indicator":
            return float(iteration == 0)
        return self.params.beta_decay**iteration

    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> DaggerPlan:
        return DaggerPlan(self.beta(iteration))

    def decide(self, step: StepView, plan: DaggerPlan) -> Decision:
        expert_drives = bool(step.rng.random() < plan.beta)
        return Decision(expert_drives=expert_drives, query=True)
