"""DAgger (Ross et al. 2011): roll out the beta-mixture of expert and learner, label every state.

At iteration i the executed action is the expert's with probability beta_i, else the learner's;
every visited state is queried. beta_i = max(0, 1 - i / N) (``linear``) or p ** i
(``exponential``); D0 already plays DAgger's pure-expert first round.
"""

from __future__ import annotations

from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, Decision, Plan, StepView
from sdagger_cli.config.schema import check_ranges, ranged
from sdagger_cli.errors import UserInputError


@dataclass
class DaggerParams:
    beta_schedule: str = "linear"
    """linear: beta_i = 1 - i/N; exponential: beta_i = beta_decay ** i."""
    beta_decay: float = ranged(0.5, 0.0, 1.0, hi_open=True)
    """In [0, 1)."""

    def validate(self) -> None:
        check_ranges("algo", self)
        if self.beta_schedule not in ("linear", "exponential"):
            raise UserInputError(
                f"config: algo.beta_schedule must be linear or exponential, got "
                f"{self.beta_schedule!r}"
            )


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
        if self.params.beta_schedule == "linear":
            return max(0.0, 1.0 - iteration / self.config.loop.iterations)
        return self.params.beta_decay**iteration

    def begin_iteration(self, iteration, validation, own_drive=None,
                        generator=None) -> DaggerPlan:
        return DaggerPlan(self.beta(iteration))

    def decide(self, step: StepView, plan: DaggerPlan) -> Decision:
        expert_drives = bool(step.rng.random() < plan.beta)
        return Decision(expert_drives=expert_drives, query=True)
