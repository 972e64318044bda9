"""The algorithm interface (Algorithm 1's blue lines): what an algorithm prepares before an
iteration, what it sees at each step, and what it decides there. The rollout engine that drives
the cars and asks it is :mod:`sdagger_cli.algorithms.rollout`.

An algorithm is a subclass of :class:`Algorithm` with a ``Params`` dataclass (``validate()``)
and :meth:`Algorithm.decide`: at each step, who drives and whether the state is queried
(labelled by the expert and added to D'). Its learner is one network or, with
:class:`LearnerParams`' ``members`` above 1, an ensemble of them, apart from its gate.
Everything ``decide`` needs beyond the step comes in the iteration's :class:`Plan`, which
:meth:`Algorithm.begin_iteration` returns and whose :meth:`Plan.log` is the iteration row's
record of it. An algorithm can also change how its learner is trained (:meth:`Algorithm.fit`),
or collect its data without the rollout (:meth:`Algorithm.gather`, as behaviour cloning does).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from sdagger_cli.algorithms.budget import BUDGET_PROTOCOLS
from sdagger_cli.algorithms.types import CollectStats, Decision, Plan, StepView, Streams
from sdagger_cli.config.ranges import check_ranges, ranged
from sdagger_cli.config.schema import Config
from sdagger_cli.data.drives import SoloDrive
from sdagger_cli.data.samples import Samples
from sdagger_cli.learning.members import member_seeds, train_members
from sdagger_cli.learning.policy import EnsemblePolicy, Policy, PolicyOutput
from sdagger_cli.learning.train import train_policy
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert


@dataclass
class LearnerParams:
    """The learner, apart from the gate: the fields every algorithm's ``Params`` inherits
    (``algo.members``, ``algo.bootstrap``), so that an ensemble's gain can be measured apart
    from the rule that uses its doubt (the "BC x5" and "DAgger x5" controls,
    algorithms.controls)."""

    members: int = ranged(1, 1, 64)
    """K, the networks acting as one (learning.policy.EnsemblePolicy: mean action; doubt, their
    action variance), in [1, 64]. Member 0 is the shared pi_0; the other K - 1 are trained on
    D0 from seeds of the stream ``init``, kept in the shared start (runs.shared), and every
    retraining fits all K, each warm-started from itself."""
    bootstrap: bool = False
    """Bag the members: each retraining fits member k on its own bootstrap resample of D_i
    (learning.members.bootstrap_indices), as ThriftyDAgger's reference does; the initial
    members are trained on all of D0."""

    def validate(self) -> None:
        check_ranges("algo", self)


@dataclass
class EmptyParams(LearnerParams):
    """An algorithm without parameters of its own (the learner's only)."""


class Algorithm:
    """Base class; see the module docstring. Subclasses are registered with ``@register``."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    """How tables and legends name it (set by ``@register``)."""
    rank: ClassVar[int] = 1000
    """Its place wherever algorithms are listed (set by ``@register``)."""
    cite: ClassVar[str] = ""
    """Its paper, as ``sdagger algos`` lists it (set by ``@register``)."""
    Params: ClassVar[type] = EmptyParams
    gates_on_class_head: ClassVar[bool] = False
    """Whether its queries are gated on the policy's P(unsafe) (the class head): the report
    draws these algorithms' detector AUROC apart from the others', where it is only measured."""
    control_of: ClassVar[str] = ""
    """A control: the algorithm it is, with another learner (algorithms.controls) or another
    gate (the random and oracle gates, SafeDAgger's brackets); the report keeps it out of the
    interactive methods and of the beyond-the-paper family. Empty for an algorithm."""
    budget_interventions: ClassVar[bool] = False
    """Under a budget-matched gate: whether the expert, once a queried state hands it the car,
    drives until :meth:`budget_decision` hands back, every state labelled and counted against T
    (algorithms.budget); False: it drives the queried state alone (SafeDAgger's hand-over)."""
    rules: ClassVar[tuple[str, ...]] = ()
    """The names of its take-over rules (:attr:`Decision.rule`), each counted per iteration
    from 0 (rollout.CollectStats.takeovers_by_rule)."""

    def __init__(self, config: Config, params: Any):
        self.config = config
        self.params = params

    @property
    def learner_params(self) -> LearnerParams:
        """Its learner's settings (:class:`LearnerParams`; the defaults, one network, for a
        ``Params`` that does not inherit them)."""
        return self.params if isinstance(self.params, LearnerParams) else LearnerParams()

    def relative_cost(self) -> float:
        """Its run's cost relative to one policy's (compare starts the costliest jobs first):
        its members."""
        return float(self.learner_params.members)

    # -- learning ----------------------------------------------------------------------------
    def fit(self, samples: Samples, generator: torch.Generator, init, epochs: int | None):
        """pi_i = argmin l_supervised(pi, pi*, D_i) (Eq. primary), warm-started from ``init``;
        with K members (:class:`LearnerParams`), each of them, from seeds of ``generator``
        (learning.members, side by side in ``train.member_workers`` processes)."""
        config, learner = self.config_for(epochs), self.learner_params
        rows = self.class_rows(len(samples))
        if learner.members == 1 and not learner.bootstrap:
            return train_policy(samples, config, generator, init, class_rows=rows).policy
        previous = members_of(init) if init is not None else [None] * learner.members
        members = train_members(samples, config, member_seeds(generator, len(previous)),
                                previous, bootstrap=learner.bootstrap, class_rows=rows)
        return members[0] if len(members) == 1 else EnsemblePolicy(members, config.labels)

    def class_rows(self, n: int) -> np.ndarray | None:
        """The rows of D_i (of ``n``) the class head learns from; None (the default): D_i's
        held-out split (learning.train.train_policy)."""
        return None

    def config_for(self, epochs: int | None) -> Config:
        """The config, with ``train.epochs`` replaced when retraining for ``epochs``."""
        if epochs is None:
            return self.config
        train = dataclasses.replace(self.config.train, epochs=epochs)
        return dataclasses.replace(self.config, train=train)

    def initial_learner(self, pi0: Policy, d0: Samples, generator: torch.Generator,
                        trained_on_d0: Callable[[list[int]], list[Policy]] | None = None):
        """The learner the iterations start from; by default the shared pi_0 itself.
        ``trained_on_d0(member_seeds)`` gives policies trained on D0, one from each seed,
        cached in the shared start (runs.shared.shared_members); None: train them here.
        By default the shared pi_0 itself or, with K members, pi_0 and K - 1 policies trained
        on D0 from seeds of ``generator`` (so every ensemble of one seed starts alike)."""
        count = self.learner_params.members
        if count == 1:
            return pi0

        def train(seeds: list[int]) -> list[Policy]:
            return train_members(d0, self.config, seeds)

        others = (trained_on_d0 or train)(member_seeds(generator, count - 1))
        return EnsemblePolicy([pi0, *others], self.config.labels)

    # -- the run around it (runs.loop.Run) ----------------------------------------------------
    def check_settings(self) -> None:
        """Its parameters against the rest of the run's config, before anything is written
        (``Params.validate`` sees the ``algo`` group alone); raises UserInputError in one line.
        Default: nothing to check."""

    def start_run(self, store: Path, streams: Streams, rows: int) -> None:
        """Called once before the run's first iteration (or its resume): ``store``, a folder of
        the run for what the algorithm labels and keeps beside D_i; ``streams``, the run's
        seed streams (runs.seeds); ``rows``, the rows already committed (0 for a new run).
        Default: nothing."""

    def after_fit(self, learner, iteration: int):
        """pi_i as the round that follows drives it, after it was fitted (pi_0 included:
        ``iteration`` 0); default: ``learner`` itself."""
        return learner

    def planning_report(self, learner, validation: dict) -> dict:
        """The report :meth:`begin_iteration` plans from: by default ``validation``, pi_i's
        on the pre-collected validation set (learning.evaluate.validation_report)."""
        return validation

    def labels_charged(self, iteration: int) -> int:
        """The expert labels round ``iteration`` spent outside its rollout, paid from its
        budget T (its row's ``detector_labels``; the rollout spends T minus them). Default:
        none."""
        return 0

    # -- an iteration's rollout ---------------------------------------------------------------
    def begin_iteration(self, iteration: int, validation: dict,
                        solo_drive: Callable[..., SoloDrive],
                        generator: torch.Generator | None = None) -> Plan:
        """The plan of iteration ``iteration``, prepared from the learner's validation report
        and, where it needs them, ``solo_drive()`` (always given; it drives only when called):
        its outputs over ``loop.calibration_steps`` states it drives to alone
        (rollout.drive_alone; ``solo_drive(keep_observations=True)`` keeps what it saw too).
        ``generator`` (the seed stream ``risk``) is for what an algorithm trains here. Default:
        the empty plan."""
        return Plan()

    def round_risk(self, frames: np.ndarray, speeds: np.ndarray, output: PolicyOutput,
                   plan: Plan) -> np.ndarray | None:
        """A risk score per car of one rollout round (:attr:`StepView.risk`), from the
        observations and the learner's output; None (the default) for an algorithm without
        one."""
        return None

    def decide(self, step: StepView, plan: Plan) -> Decision:
        """Who drives at ``step`` and whether it is queried, under this iteration's ``plan``."""
        raise NotImplementedError

    def after_step(self, car: int, step: StepView, decision: Decision, action: np.ndarray,
                   left_road: bool, plan: Plan) -> None:
        """Called by the rollout after car ``car`` (its index in the fleet) executed ``action``
        for ``decision``; ``left_road``: that step left the road (the car then restarts). For an
        algorithm whose plan follows its rollout as it happens (ThriftyDAgger's per-episode
        thresholds, the mutable part of its plan) or that keeps its rollouts (its Q_risk
        transitions). Default: nothing."""

    def gather(self, plan: Plan, env: TrackEnv, learner, expert: Expert, budget: int,
               rng: np.random.Generator, max_steps: int) -> tuple[Samples, CollectStats] | None:
        """An iteration's data collected without the interactive rollout (rollout.collect
        calls it first, with its own arguments), as behaviour cloning collects expert-driven
        samples; None (the default): the rollout."""
        return None

    def resumed(self, learner, samples: Samples) -> None:
        """Called when a run resumes with the learner it loaded and D_i, so an algorithm can
        rebuild what its :meth:`fit` kept in memory. Default: nothing."""

    def iteration_state(self) -> dict[str, np.ndarray] | None:
        """What this iteration added to what the algorithm keeps across iterations (arrays by
        name), saved with the iteration before its row commits (runs.rundir's
        algorithm_state), so that a resumed run is the uninterrupted one; None (the default):
        it keeps nothing."""
        return None

    def restore(self, states: list[dict[str, np.ndarray]]) -> None:
        """On resume, before :meth:`resumed`: :meth:`iteration_state` of iterations 1..k, in
        order, to rebuild that memory. Default: nothing."""

    # -- budget-matched gates (algorithms.budget) ----------------------------------------------
    def gate_score(self, step: StepView, plan: Plan) -> float | None:
        """Under ``loop.protocol=budget`` or ``budget_pool``: how much the state of ``step``
        deserves a label, higher first; the shared mechanism of algorithms.budget turns it into
        exactly T queries a round. None (the default): the algorithm has no gate to match and
        decides by :meth:`decide` under every protocol."""
        return None

    def budget_decision(self, step: StepView, plan: Plan, query: bool) -> Decision:
        """The decision at a step the budget-matched gate has ruled on: the expert takes over
        and the state is queried, or the learner drives on (SafeDAgger's hand-over)."""
        return Decision(expert_drives=query, query=query)

    @property
    def budget_matched(self) -> bool:
        """Whether its rounds run under a budget-matched gate: a budget protocol, and a
        :meth:`gate_score` of its own."""
        return self.config.loop.protocol in BUDGET_PROTOCOLS and self.has_gate_score()

    @classmethod
    def has_gate_score(cls) -> bool:
        """Whether it overrides :meth:`gate_score`. One that does not (BC, DAgger) runs its own
        rule under the paper's protocol and under either budget protocol alike, so a finished
        run under one is the run under the others (runs.grid.plan reuses it)."""
        return cls.gate_score is not Algorithm.gate_score

    def plan_log(self, plan: Plan) -> dict[str, Any]:
        """What the round's row records of ``plan`` (:meth:`Plan.log`); under a budget-matched
        gate without the fixed ``threshold``, which no decision used (the row's
        ``budget_threshold`` holds the gate's)."""
        log = plan.log()
        return {k: v for k, v in log.items() if k != "threshold"} if self.budget_matched else log

    @property
    def calibrating(self) -> bool:
        """Whether thresholds are set per iteration (``loop.protocol=calibrated``) rather than
        fixed by the algorithm's own rule (``paper``, the default)."""
        return self.config.loop.protocol == "calibrated"

    def hand_over_threshold(self, fixed: float, own_scores: Callable[[], np.ndarray]) -> float:
        """``fixed`` under the paper protocol; under ``calibrated``, the threshold that
        ``loop.query_rate`` of ``own_scores()`` (the learner's scores over its own drive)
        exceed (:func:`calibrated_threshold`)."""
        if not self.calibrating:
            return fixed
        return calibrated_threshold(own_scores(), self.config.loop.query_rate)

def members_of(learner) -> list:
    """A learner's networks: an ensemble's members, or the one policy."""
    return list(learner.members) if isinstance(learner, EnsemblePolicy) else [learner]


def calibrated_threshold(scores: np.ndarray, query_rate: float) -> float:
    """The threshold that ``query_rate`` of ``scores`` exceed (their 1 - rate quantile): how the
    interactive algorithms set their hand-over rule before an iteration, on the learner's own
    drive (rollout.drive_alone), so that a policy that is rarely unsafe still spends its
    budget of T queries."""
    return float(np.quantile(np.asarray(scores, np.float64), 1.0 - query_rate))


def unsafe_threshold_field():
    """The ``unsafe_threshold`` field of the algorithms that threshold P(unsafe): 0.5 (the
    paper's P(safe) >= 0.5 is safe), in (0, 1)."""
    return ranged(0.5, 0.0, 1.0, lo_open=True, hi_open=True)
