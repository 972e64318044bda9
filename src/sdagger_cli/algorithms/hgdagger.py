"""HG-DAgger (Kelly et al. 2019, "HG-DAgger: Interactive Imitation Learning with Human
Experts", their Algorithm 1): the expert gates. The learner drives until the expert judges the
car unsafe; the expert then takes control, drives until the car is safe again, and hands back.
Every state the expert drives during an intervention is labelled and aggregated (a query);
nothing else is.

The expert's judgement here is the car's safety margin as an expert watching it sees it
(:meth:`StepView.edge_margin`): the distance from the car's centre to the nearer road edge
(the car leaves the road at 0; half the 7 m road on the centreline) and the time until its
course reaches the edge it is heading for. It takes over when
- the margin is below ``algo.takeover_margin_m`` (1.5 m: the centre 2 m off the centreline,
  the body's 1 m half-width then 0.5 m from the edge; rule "margin"), or
- the course reaches the edge within ``algo.takeover_horizon_s`` (2 s: 20 steps; at 10 m/s a
  course error of about 6 deg from 1.5 m off the centreline; rule "heading");
and hands back once the margin is at least ``algo.handback_margin_m`` (2.5 m: within 1 m of
the centreline) and the course does not reach the edge within the horizon. The row counts
``takeovers_margin``, ``takeovers_heading`` and ``handbacks``. These margins leave the expert's
own driving (0.04-0.07 m mean offset) well inside; docs/archive/protocol-2.md has a
sensitivity run over the two take-over thresholds.

Reference: ryanhoque/thriftydagger runs HG-DAgger as ``thrifty(..., num_nets=1,
hg_dagger=hg_dagger_wait)``: a human presses a key to take over and to hand back, and the
intervention's states are aggregated. Ours, and every departure as a named variant:
- the key press is this geometric judgement (we have no human); its thresholds are the
  variant knobs (``algo.takeover_margin_m``, ``algo.takeover_horizon_s``,
  ``algo.handback_margin_m``);
- the reference also runs one policy (num_nets=1) and retrains it from scratch every
  iteration; ours warm-starts (``loop.warm_start``, the project's shared choice).
A gate on the tracking error (0.22 m offset or 1 deg course error) would fire on the expert's
own driving, which crosses those bounds; the edge margin leaves it well inside.

Under ``loop.protocol=budget`` (algorithms.budget) the judgement is a score
(:func:`danger`): each take-over threshold over the car's value, ``takeover_margin_m`` /
margin and ``takeover_horizon_s`` / seconds, the larger of the two, so that it exceeds 1
exactly where a rule above fires. The gate's running threshold on it replaces the two fixed
ones; the expert then drives until the hand-back rule above, every state labelled and counted
against T, as the reference's intervention (:attr:`Algorithm.budget_interventions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, LearnerParams
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.config.ranges import check_ranges, ranged
from sdagger_cli.errors import UserInputError


@dataclass
class HgDaggerParams(LearnerParams):
    takeover_margin_m: float = ranged(1.5, 0.0, 100.0, lo_open=True)
    """The expert takes over when the car's centre is nearer the road edge than this (m, in
    (0, 100]) ..."""
    takeover_horizon_s: float = ranged(2.0, 0.0, 600.0, lo_open=True)
    """... or its course reaches the edge within this many seconds (in (0, 600])."""
    handback_margin_m: float = ranged(2.5, 0.0, 100.0, lo_open=True)
    """The expert hands back once the margin is at least this (m, in [takeover, 100]) and the
    course does not reach the edge within ``takeover_horizon_s``."""

    def validate(self) -> None:
        check_ranges("algo", self)
        if not self.handback_margin_m >= self.takeover_margin_m:
            raise UserInputError("config: algo.handback_margin_m must be at least "
                                 "algo.takeover_margin_m")


SMALLEST_MARGIN = 1e-3
"""A margin (m) or a time to the edge (s) below it is scored as it: :func:`danger` stays
finite at the edge itself."""


def danger(margin_m: float, seconds: float, params: HgDaggerParams) -> tuple[float, str]:
    """The budget-matched score of a car with ``margin_m`` to the edge, reached in ``seconds``:
    max(takeover_margin_m / margin, takeover_horizon_s / seconds), each value floored at
    :data:`SMALLEST_MARGIN` (0 when the course runs parallel), and the rule of the larger
    ("margin" first on a tie). Finite, and above 1 exactly where :func:`unsafe_rule` fires."""
    by_margin = params.takeover_margin_m / max(margin_m, SMALLEST_MARGIN)
    by_heading = (0.0 if math.isinf(seconds)
                  else params.takeover_horizon_s / max(seconds, SMALLEST_MARGIN))
    return (by_margin, "margin") if by_margin >= by_heading else (by_heading, "heading")


def unsafe_rule(margin_m: float, seconds: float, params: HgDaggerParams) -> str:
    """The take-over rule a car with ``margin_m`` to the edge, reached in ``seconds``, breaks:
    "margin", "heading", or "" when it is safe."""
    if margin_m < params.takeover_margin_m:
        return "margin"
    if seconds < params.takeover_horizon_s:
        return "heading"
    return ""


@register("hgdagger", title="HG-DAgger", rank=60, cite="Kelly et al. 2019")
class HgDagger(Algorithm):
    Params = HgDaggerParams
    rules = ("margin", "heading")
    budget_interventions = True

    def decide(self, step: StepView, plan: Plan) -> Decision:
        margin, seconds = step.edge_margin()
        rule = unsafe_rule(margin, seconds, self.params)
        if not (step.expert_in_control or rule):
            return Decision(expert_drives=False, query=False)
        return self.intervene(step, margin, seconds, rule)

    def intervene(self, step: StepView, margin: float, seconds: float, rule: str) -> Decision:
        """The expert drives and labels the state; it hands back once the car has recovered
        (margin at least ``handback_margin_m``, the edge beyond the horizon)."""
        params = self.params
        recovered = margin >= params.handback_margin_m and seconds >= params.takeover_horizon_s
        return Decision(expert_drives=True, query=True, hand_back=recovered,
                        rule="" if step.expert_in_control else rule)

    def gate_score(self, step: StepView, plan: Plan) -> float:
        """Budget-matched: the car's :func:`danger` (watching it counts as consulting the
        expert, as under the paper's rule)."""
        return danger(*step.edge_margin(), self.params)[0]

    def budget_decision(self, step: StepView, plan: Plan, query: bool) -> Decision:
        """Not queried: the learner drives on. Queried, or an intervention in progress: the
        expert drives until the hand-back rule, the take-over counted under the rule of the
        larger ratio (:func:`danger`)."""
        if not query:
            return Decision(expert_drives=False, query=False)
        margin, seconds = step.edge_margin()
        return self.intervene(step, margin, seconds, danger(margin, seconds, self.params)[1])
