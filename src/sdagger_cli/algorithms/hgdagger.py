"""HG-DAgger (Kelly et al. 2019, "HG-DAgger: Interactive Imitation Learning with Human
Experts"): the expert gates. The learner drives until the expert judges the car unsafe; the
expert then takes control and drives until the car is recovered, and hands back. Every state
the expert drives during an intervention is labelled and aggregated (a query); nothing else is.

The expert's criterion here is geometric, the car's tracking error as the expert sees it
(:meth:`StepView.tracking_error`): take over when |lateral offset| > ``algo.takeover_lateral_m``
or |course error| > ``algo.takeover_course_deg``; hand back when both are below
``algo.handback_lateral_m`` and ``algo.handback_course_deg``. The take-over defaults are what
the expert itself calls unsafe: the offset (0.22 m) and the course error (1.0 deg) at which its
own correction, k_lateral * offset or k_heading * error (conf/expert/paper.yaml), alone reaches
tau_safe's 0.25 deg of steering (labels.action_scale). The hand-back defaults are half of them
(hysteresis). Watching the car counts as consulting the expert on every step the learner
drives (``expert_calls``), as a human gate does.

Kelly et al. gate with a human and also train a doubt estimate for risk at run time; the
reference code (ryanhoque/thriftydagger, ``thrifty(..., hg_dagger=...)``, ``num_nets=1``)
runs one policy whose intervention starts and ends on a key press, and aggregates the
intervention's states. Our gate is the expert's geometry instead of a key; the rest is theirs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, Decision, StepView
from sdagger_cli.config.schema import check_ranges, ranged
from sdagger_cli.errors import UserInputError


@dataclass
class HgDaggerParams:
    takeover_lateral_m: float = ranged(0.22, 0.0, 100.0, lo_open=True)
    """The expert takes over beyond this |lateral offset| (m, in (0, 100]): k_lateral * 0.22 m
    = 0.25 deg."""
    takeover_course_deg: float = ranged(1.0, 0.0, 180.0, lo_open=True)
    """... or beyond this |course error| (deg, in (0, 180]): k_heading * 1 deg = 0.25 deg of
    steering."""
    handback_lateral_m: float = ranged(0.11, 0.0, 100.0, lo_open=True)
    """The expert hands back once |lateral offset| is below this (m, in (0, takeover]) ..."""
    handback_course_deg: float = ranged(0.5, 0.0, 180.0, lo_open=True)
    """... and |course error| below this (deg, in (0, takeover])."""

    def validate(self) -> None:
        check_ranges("algo", self)
        if not self.handback_lateral_m <= self.takeover_lateral_m:
            raise UserInputError("config: algo.handback_lateral_m must be at most "
                                 "algo.takeover_lateral_m")
        if not self.handback_course_deg <= self.takeover_course_deg:
            raise UserInputError("config: algo.handback_course_deg must be at most "
                                 "algo.takeover_course_deg")


@register("hgdagger", title="HG-DAgger", rank=60, cite="Kelly et al. 2019")
class HgDagger(Algorithm):
    Params = HgDaggerParams

    def decide(self, step: StepView) -> Decision:
        params = self.params
        lateral, course = step.tracking_error()
        course_deg = abs(math.degrees(course))
        unsafe = (abs(lateral) > params.takeover_lateral_m
                  or course_deg > params.takeover_course_deg)
        if not (step.expert_in_control or unsafe):
            return Decision(expert_drives=False, query=False)
        recovered = (abs(lateral) < params.handback_lateral_m
                     and course_deg < params.handback_course_deg)
        return Decision(expert_drives=True, query=True, hand_back=recovered)
