"""EnsembleDAgger (Menda et al. 2019): K policies; their mean drives. When the ensemble's doubt
(the spread of its members' actions) exceeds a threshold, the expert takes control and the
state is queried. The threshold is ``algo.doubt_threshold`` or, when that is null (the default),
calibrated before every iteration so that ``algo.query_rate`` of the states the ensemble
reaches driving alone would be flagged (base.calibrated_threshold), as SafeDAgger's and
Selective SafeDAgger's are: a fixed threshold either never or always fires as the members agree
more with training. With ``algo.discrepancy: true`` the expert is also consulted at every step
(counted as a decision call) and takes over when ||mean - pi*|| > ``algo.discrepancy_l2``.

Doubt is the norm of the members' per-action standard deviation in the scaled units of the l2
metric (labels.action_scale), so it is comparable with tau_safe. Member 0 is the shared pi_0;
the others are trained from their own initialisations on the same D0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import (
    Algorithm,
    Decision,
    StepView,
    calibrated_threshold,
    check_query_rate,
)
from sdagger_cli.config import LabelsConfig
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import action_scale, scaled_l2
from sdagger_cli.train import Policy, PolicyOutput, train_policy


@dataclass
class EnsembleParams:
    members: int = 5
    doubt_threshold: float | None = None
    query_rate: float = 0.1
    discrepancy: bool = False
    discrepancy_l2: float = 0.5

    def validate(self) -> None:
        if self.members < 2:
            raise UserInputError("config: algo.members must be at least 2")
        if self.doubt_threshold is not None and not self.doubt_threshold > 0:
            raise UserInputError("config: algo.doubt_threshold must be > 0 (or null)")
        check_query_rate(self.query_rate)
        if not self.discrepancy_l2 > 0:
            raise UserInputError("config: algo.discrepancy_l2 must be > 0")


class EnsembleOutput(PolicyOutput):
    """The members' mean action and class probabilities, plus their doubt per sample."""

    def __init__(self, steering, speed, class_probs, doubt):
        super().__init__(steering, speed, class_probs)
        self.doubt = doubt


class EnsemblePolicy:
    """K policies acting as one: mean action, mean class probabilities, and doubt."""

    def __init__(self, members: list[Policy], labels: LabelsConfig):
        self.members = members
        self.labels = labels
        self.device = members[0].device

    def _combine(self, outputs: list[PolicyOutput]) -> EnsembleOutput:
        actions = np.stack([o.actions for o in outputs])
        spread = actions.std(axis=0)
        spread[:, 0] = np.degrees(spread[:, 0])
        doubt = np.sqrt(np.sum((spread * action_scale(self.labels)) ** 2, axis=1))
        mean = actions.mean(axis=0)
        probs = np.mean([o.class_probs for o in outputs], axis=0)
        return EnsembleOutput(mean[:, 0], mean[:, 1], probs, doubt)

    def act(self, frames, speeds) -> EnsembleOutput:
        return self._combine([m.act(frames, speeds) for m in self.members])

    def predict(self, samples, batch_size: int = 256) -> EnsembleOutput:
        return self._combine([m.predict(samples, batch_size) for m in self.members])


def member_generators(generator: torch.Generator, count: int) -> list[torch.Generator]:
    seeds = torch.randint(0, 2**62, (count,), generator=generator).tolist()
    return [torch.Generator().manual_seed(int(s)) for s in seeds]


@register("ensembledagger")
class EnsembleDagger(Algorithm):
    Params = EnsembleParams

    def relative_cost(self) -> float:
        return float(self.params.members)

    def initial_learner(self, pi0, d0, generator, progress=None):
        others = [
            train_policy(d0, self.config, g, None, progress).policy
            for g in member_generators(generator, self.params.members - 1)
        ]
        return EnsemblePolicy([pi0, *others], self.config.labels)

    def fit(self, samples, generator, init, epochs, progress=None):
        config = self.config_for(epochs)
        previous = init.members if init is not None else [None] * self.params.members
        members = [
            train_policy(samples, config, g, member, progress).policy
            for g, member in zip(member_generators(generator, len(previous)), previous,
                                 strict=True)
        ]
        return EnsemblePolicy(members, config.labels)

    def begin_iteration(self, iteration, learner, validation, own_drive=None):
        self._threshold = self.params.doubt_threshold
        if self._threshold is None:
            doubt = own_drive().doubt
            self._threshold = calibrated_threshold(doubt, self.params.query_rate)
        return {"threshold": round(self._threshold, 6)}

    def decide(self, step: StepView) -> Decision:
        hand_over = step.doubt is not None and step.doubt > self._threshold
        if not hand_over and self.params.discrepancy:
            error = float(scaled_l2(step.action, step.expert_action(), self.config.labels))
            hand_over = error > self.params.discrepancy_l2
        return Decision(expert_drives=hand_over, query=hand_over)
