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
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch

from sdagger_cli.config.schema import Config, check_ranges, ranged
from sdagger_cli.data.samples import Samples
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import SAFE
from sdagger_cli.learning.members import member_seeds, train_members
from sdagger_cli.learning.policy import EnsemblePolicy, Policy, PolicyOutput
from sdagger_cli.learning.train import train_policy
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert, wrap_angle

if TYPE_CHECKING:
    from sdagger_cli.algorithms.rollout import CollectStats, OwnDrive


@dataclass(frozen=True)
class Decision:
    """One step's choice: who executes the action, and whether the state is queried."""

    expert_drives: bool
    query: bool
    trigger_class: int = -1
    """The class (index into CLASS_NAMES) that made the algorithm query, or -1."""
    hand_back: bool = False
    """Gated algorithms (HG-, Lazy-, ThriftyDAgger): the expert drives this step and gives the
    car back for the next. Without it, an expert who drives stays in control
    (:attr:`StepView.expert_in_control`) until a step hands back or the car restarts."""
    executed: np.ndarray | None = None
    """The action the car executes instead of the driver's clean one (LazyDAgger's noisy
    expert); the label of a queried state stays the clean expert action."""
    rule: str = ""
    """Gated algorithms: the rule that made the expert take over at this step (one of the
    algorithm's :attr:`Algorithm.rules`, e.g. ThriftyDAgger's "novelty" or "risk"); counted in
    the iteration's ``CollectStats.takeovers_by_rule`` (algorithms.rollout). Empty when no rule
    fired."""


class StepView:
    """What an algorithm sees at one step: the learner's output for the car's current
    observation (a batch of one), whether the expert is in control of the car, the
    algorithm's own risk score of the state (:meth:`Algorithm.round_risk`), and, on request,
    the expert's action or the expert's view of the car's tracking error (calls the rollout
    counts)."""

    def __init__(self, output: PolicyOutput, expert_fn, rng: np.random.Generator,
                 car: TrackEnv | None = None, expert_in_control: bool = False,
                 risk: float | None = None):
        self.action = output.actions[0]
        self.class_probs = output.class_probs[0]
        self.doubt = None if output.doubt is None else float(output.doubt[0])
        self.rng = rng
        self.expert_in_control = expert_in_control
        """The expert drove this car's previous step and did not hand back (False at a
        start or restart)."""
        self.risk = risk
        self._car = car
        self._expert_fn = expert_fn
        self._expert_action: np.ndarray | None = None
        self._watched = False

    @property
    def car_id(self) -> int:
        """Which car this step is: a key that is the same for all of one car's steps in a
        rollout (restarts included)."""
        return id(self._car)

    @property
    def predicted_class(self) -> int:
        """The classifier's class, decided as the paper makes its labels: first safe or not
        (P(safe) >= 0.5, Eq. l2_norm_metric), then, if unsafe, the likeliest unsafe class."""
        return predicted_class(self.class_probs)

    @property
    def expert_consulted(self) -> bool:
        return self._expert_action is not None or self._watched

    def edge_margin(self) -> tuple[float, float]:
        """(distance m from the car's centre to the nearer road edge, seconds until its course
        reaches the edge it is heading for at its current speed; inf when it runs parallel):
        the safety margin an expert watching the car sees (HG-DAgger's gate; the car leaves
        the road when the first is negative, sim/env.py). It counts as consulting the expert."""
        self._watched = True
        state = self._car.state
        half = self._car.track.width / 2
        course = wrap_angle(state.course - self._car.track.heading_at(state.s))
        drift = state.speed * math.sin(course)  # m/s, positive to the left (lateral's sign)
        ahead = half - state.lateral if drift > 0 else half + state.lateral
        seconds = ahead / abs(drift) if drift != 0 else math.inf
        return half - abs(state.lateral), max(seconds, 0.0)

    def tracking_error(self) -> tuple[float, float]:
        """(lateral offset m, course error rad) of the car, signed as in sim/track.py: what an
        expert watching the car sees. It counts as consulting the expert."""
        self._watched = True
        state = self._car.state
        return state.lateral, wrap_angle(state.course - self._car.track.heading_at(state.s))

    def expert_action(self) -> np.ndarray:
        if self._expert_action is None:
            self._expert_action = np.asarray(self._expert_fn(), np.float64)
        return self._expert_action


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


DETECTORS = ("holdout", "own_drive")
"""``algo.detector``'s values: where the class head learns (algorithms.detector)."""
DETECTOR_NETWORKS = ("shared_head", "dedicated")
"""``algo.detector_network``'s values: what learns on the own drives (algorithms.detector)."""


@dataclass
class DetectorParams(LearnerParams):
    """The parameters of an algorithm gated by the class head as an unsafe detector
    (SafeDAgger, Selective SafeDAgger): where that head learns (algorithms.detector)."""

    detector: str = "holdout"
    """holdout (the default): on D_i's held-out split, labelled by pi_i's error there
    (learning.train); own_drive (a named variant, issue 23): also on expert-labelled drives of
    the learner itself, each drive's labels charged to the next round's budget T
    (algorithms.detector)."""
    detector_labels: int = ranged(100, 1, 10**6)
    """own_drive: the car-steps of each drive, one expert label each; fewer than
    ``loop.queries_per_iteration``. Unused under holdout."""
    detector_stride: int = ranged(10, 1, 10**4)
    """own_drive: the drive labels one car-step in every ``detector_stride`` (of all cars, in
    the rollout's order); the steps between cost no label."""
    detector_epochs: int = ranged(50, 1, 10**4)
    """own_drive: epochs of the class head's retraining on the drives (trunk frozen)."""
    detector_lr: float = ranged(1e-3, 0.0, 1.0, lo_open=True)
    """own_drive: the learning rate of that retraining (NAdam, as learning.train's); in
    (0, 1]."""
    detector_network: str = "shared_head"
    """own_drive: what learns on the drives: shared_head (the default: pi_i's class head, its
    trunk frozen, Zhang and Cho's shared features) or dedicated (a named variant: a copy of
    pi_i's whole network trained on the class loss alone; algorithms.detector)."""

    def validate(self) -> None:
        check_ranges("algo", self)
        if self.detector == "own_drive" and self.members > 1:
            raise UserInputError("config: algo.detector=own_drive retrains one network's class "
                                 "head; it takes algo.members=1")
        if self.detector not in DETECTORS:
            raise UserInputError(f"config: algo.detector must be one of {', '.join(DETECTORS)}, "
                                 f"got {self.detector!r}")
        if self.detector_network not in DETECTOR_NETWORKS:
            raise UserInputError(f"config: algo.detector_network must be one of "
                                 f"{', '.join(DETECTOR_NETWORKS)}, got {self.detector_network!r}")


@dataclass(frozen=True)
class Plan:
    """What an algorithm prepares before an iteration's rollout and :meth:`Algorithm.decide`
    reads at every step of it (:meth:`Algorithm.begin_iteration`): one small dataclass per
    algorithm. This one is empty, for an algorithm that prepares nothing."""

    def log(self) -> dict[str, Any]:
        """What the iteration's row records of the plan (runs.records.IterationRow's
        ``dominant``, ``threshold``, ...), as the plan was prepared."""
        return {}


@dataclass(frozen=True)
class ThresholdPlan(Plan):
    """An iteration's hand-over threshold (:meth:`Algorithm.hand_over_threshold`)."""

    threshold: float

    def log(self) -> dict[str, Any]:
        return {"threshold": round(self.threshold, 6)}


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
    """A control (algorithms.controls): the algorithm it is, with another learner; the report
    keeps it out of the interactive methods and of the beyond-the-paper family. Empty for an
    algorithm."""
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

    def own_drive_detector(self) -> DetectorParams | None:
        """Its parameters when its class head learns on its own drives after every fit
        (``algo.detector=own_drive``, algorithms.detector); None, the default, when it
        learns on D_i's held-out split only."""
        params = self.params
        if isinstance(params, DetectorParams) and params.detector == "own_drive":
            return params
        return None

    def weakness_on_own_drives(self) -> bool:
        """Whether :meth:`begin_iteration`'s ``validation`` is pi_i's report on its own-drive
        labels (Selective SafeDAgger's ``algo.weakness_on=own_drive``) instead of on the
        pre-collected validation set (False, the default)."""
        return False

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

    # -- an iteration's rollout ---------------------------------------------------------------
    def begin_iteration(self, iteration: int, validation: dict,
                        own_drive: Callable[..., OwnDrive],
                        generator: torch.Generator | None = None) -> Plan:
        """The plan of iteration ``iteration``, prepared from the learner's validation report
        and, where it needs them, ``own_drive()`` (always given; it drives only when called):
        its outputs over ``loop.calibration_steps`` states it drives to alone
        (rollout.drive_alone; ``own_drive(keep_observations=True)`` keeps what it saw too).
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


def predicted_class(class_probs: np.ndarray, unsafe_threshold: float = 0.5) -> int:
    """SAFE when P(unsafe) = 1 - P(safe) <= ``unsafe_threshold`` (0.5: P(safe) >= 0.5), else the
    most probable unsafe class (index into CLASS_NAMES)."""
    if unsafe_probability(class_probs) <= unsafe_threshold:
        return SAFE
    return int(likeliest_unsafe_class(np.asarray(class_probs)[None])[0])


def likeliest_unsafe_class(class_probs: np.ndarray) -> np.ndarray:
    """(B,) the most probable unsafe class of each row of (B, 7) class probabilities."""
    unsafe = np.asarray(class_probs, np.float64).copy()
    unsafe[:, SAFE] = -1.0
    return np.argmax(unsafe, axis=1)


def unsafe_probability(class_probs: np.ndarray) -> np.ndarray:
    """P(unsafe) from the 7-way class head: 1 - P(safe), for one row or a (B, 7) batch."""
    return 1.0 - np.asarray(class_probs, np.float64)[..., SAFE]


def unsafe_threshold_field():
    """The ``unsafe_threshold`` field of the algorithms that threshold P(unsafe): 0.5 (the
    paper's P(safe) >= 0.5 is safe), in (0, 1)."""
    return ranged(0.5, 0.0, 1.0, lo_open=True, hi_open=True)
