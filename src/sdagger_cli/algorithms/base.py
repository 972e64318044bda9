"""What every algorithm shares: the learner it trains, and the interactive rollout of one
aggregation iteration (Algorithm 1, lines "while k <= T").

An algorithm is a subclass of :class:`Algorithm` that says, at each step, who drives and
whether the state is queried (labelled by the expert and added to D'). It can also change how
its learner is trained (:meth:`Algorithm.fit`), what it prepares from the validation set before
an iteration (:meth:`Algorithm.begin_iteration`), or how it collects data altogether
(:meth:`Algorithm.collect`, as behaviour cloning does).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch

from sdagger_cli.config.schema import Config, ranged
from sdagger_cli.data.samples import Samples, profile_length, record_state
from sdagger_cli.labels import CLASS_NAMES, SAFE, trajectory_class
from sdagger_cli.learning.policy import Policy, PolicyOutput
from sdagger_cli.learning.train import train_policy
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert, wrap_angle
from sdagger_cli.sim.fleet import Fleet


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
    :attr:`CollectStats.takeovers_by_rule`. Empty when no rule fired."""


class StepView:
    """What an algorithm sees at one step: the learner's output for the car's current
    observation (a batch of one), whether the expert is in control of the car, the
    algorithm's own risk score of the state (:meth:`Algorithm.round_risk`), and, on request,
    the expert's action or the expert's view of the car's tracking error (calls the loop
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
class CollectStats:
    """The bookkeeping of one aggregation iteration (section 2 of the budget rules)."""

    queries: int = 0
    queries_by_class: list[int] = field(default_factory=lambda: [0] * len(CLASS_NAMES))
    """Per class at query time: the class that triggered the query (selective's prediction),
    or, for an algorithm that does not classify, the state's true trajectory class."""
    true_classes: list[int] = field(default_factory=lambda: [0] * len(CLASS_NAMES))
    """Per true trajectory class (Eq. multi-class with the expert's label) of the state."""
    expert_calls: int = 0
    handovers: int = 0
    steps: int = 0
    offroad_events: int = 0
    capped: bool = False
    """The iteration ended on the step cap (``loop.max_rollout_steps``) with queries unspent."""
    takeovers_by_rule: dict[str, int] = field(default_factory=dict)
    """Per rule of the algorithm (:attr:`Algorithm.rules`): the steps at which it made the
    expert take over (:attr:`Decision.rule`)."""
    handbacks: int | None = None
    """Steps at which the expert handed the car back (:attr:`Decision.hand_back`); counted
    (from 0) for an algorithm with take-over rules only, else None."""

    @property
    def query_unsafe_share(self) -> float | None:
        """The share of queried states that were truly unsafe (Eq. l2_norm_metric)."""
        return 1.0 - self.true_classes[SAFE] / self.queries if self.queries else None

    @property
    def steps_per_query(self) -> float | None:
        return self.steps / self.queries if self.queries else None


@dataclass
class EmptyParams:
    """An algorithm without parameters of its own."""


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
    rules: ClassVar[tuple[str, ...]] = ()
    """The names of its take-over rules (:attr:`Decision.rule`), each counted per iteration
    from 0 (:attr:`CollectStats.takeovers_by_rule`)."""

    def __init__(self, config: Config, params: Any):
        self.config = config
        self.params = params

    def relative_cost(self) -> float:
        """Its run's cost relative to one policy's (compare starts the costliest jobs first)."""
        return 1.0

    # -- learning ----------------------------------------------------------------------------
    def fit(self, samples: Samples, generator: torch.Generator, init, epochs: int | None):
        """pi_i = argmin l_supervised(pi, pi*, D_i) (Eq. primary); warm-started from ``init``."""
        return train_policy(samples, self.config_for(epochs), generator, init).policy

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
        cached in the shared start (runs.shared.shared_members); None: train them here."""
        return pi0

    def begin_iteration(self, iteration: int, validation: dict,
                        own_drive: Callable[..., OwnDrive],
                        generator: torch.Generator | None = None) -> dict[str, Any]:
        """Prepare iteration ``iteration`` from the learner's validation report and, where it
        needs them, ``own_drive()`` (always given; it drives only when called): its outputs
        over ``loop.calibration_steps`` states it drives to alone (:func:`drive_alone`;
        ``own_drive(keep_observations=True)`` keeps what it saw too). ``generator`` (the seed
        stream ``risk``) is for what an algorithm trains here. What is returned is logged in
        the iteration's row."""
        return {}

    def round_risk(self, frames: np.ndarray, speeds: np.ndarray,
                   output: PolicyOutput) -> np.ndarray | None:
        """A risk score per car of one rollout round (:attr:`StepView.risk`), from the
        observations and the learner's output; None (the default) for an algorithm without
        one."""
        return None

    def decide(self, step: StepView) -> Decision:
        raise NotImplementedError

    def after_step(self, car: int, step: StepView, decision: Decision, action: np.ndarray,
                   left_road: bool) -> None:
        """Called by :meth:`collect` after car ``car`` (its index in the fleet) executed
        ``action`` for ``decision``; ``left_road``: that step left the road (the car then
        restarts). For an algorithm that learns from its rollouts as they happen
        (ThriftyDAgger's per-episode thresholds and Q_risk transitions). Default: nothing."""

    def resumed(self, learner, samples: Samples) -> None:
        """Called when a run resumes with the learner it loaded and D_i, so an algorithm can
        rebuild what its :meth:`fit` kept in memory. Default: nothing."""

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

    # -- data --------------------------------------------------------------------------------
    def collect(self, env: TrackEnv, learner, expert: Expert, budget: int,
                rng: np.random.Generator, max_steps: int) -> tuple[Samples, CollectStats]:
        """Drive until ``budget`` states are queried (or ``max_steps`` car-steps in all): the
        learner or ``expert`` drives as :meth:`decide` says; queried states are labelled by
        ``expert``. ``loop.rollout_cars`` cars (``env`` the first) drive side by side, all
        observed in every round and decided in order, so the query that reaches ``budget``
        ends the iteration on the spot."""
        config = self.config
        fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
        stats = CollectStats(takeovers_by_rule=dict.fromkeys(self.rules, 0),
                             handbacks=0 if self.rules else None)
        parts: list[Samples] = []
        previous_driver: list[str | None] = [None] * len(fleet)
        in_control = [False] * len(fleet)

        def done() -> bool:
            return stats.queries >= budget or stats.steps >= max_steps

        while not done():
            frames, speeds = fleet.observe()
            output = learner.act(frames, speeds)
            risks = self.round_risk(frames, speeds, output)
            for k, car in enumerate(fleet.cars):
                if done():
                    break
                step = StepView(output.row(k), lambda car=car: expert.act(car.state), rng, car,
                                in_control[k], None if risks is None else float(risks[k]))
                decision = self.decide(step)
                if decision.query:
                    expert_action = step.expert_action()
                    parts.append(record_state(car, expert_action, config,
                                              config.loop.query_cameras))
                    true_class = int(trajectory_class(
                        step.action, expert_action, expert.maneuver(car.state, config.labels),
                        config.labels))
                    stats.queries += 1
                    stats.true_classes[true_class] += 1
                    trigger = decision.trigger_class if decision.trigger_class >= 0 else true_class
                    stats.queries_by_class[trigger] += 1
                elif decision.expert_drives or step.expert_consulted:
                    stats.expert_calls += 1
                if decision.rule:
                    stats.takeovers_by_rule[decision.rule] = (
                        stats.takeovers_by_rule.get(decision.rule, 0) + 1)
                if stats.handbacks is not None:
                    stats.handbacks += decision.hand_back
                driver = "expert" if decision.expert_drives else "policy"
                if previous_driver[k] is not None and driver != previous_driver[k]:
                    stats.handovers += 1
                previous_driver[k] = driver
                in_control[k] = decision.expert_drives and not decision.hand_back
                if decision.executed is not None:
                    action = decision.executed
                else:
                    action = step.expert_action() if decision.expert_drives else step.action
                _, left_road = fleet.step(k, action)
                self.after_step(k, step, decision, action, left_road)
                stats.steps += 1
                if left_road:
                    stats.offroad_events += 1
                    previous_driver[k] = None
                    in_control[k] = False
        stats.capped = stats.queries < budget
        roi = config.camera.roi_height, config.camera.roi_width
        samples = Samples.concat(parts) if parts else Samples.empty(roi, profile_length(config))
        return samples, stats


@dataclass
class OwnDrive:
    """The learner's outputs over the states it reaches driving alone (:func:`drive_alone`),
    one row per car-step in the order driven; with ``keep_observations``, also what it saw,
    which car drove, and whether that step left the road (the car then restarts)."""

    class_probs: np.ndarray
    doubt: np.ndarray | None
    actions: np.ndarray | None = None
    frames: np.ndarray | None = None
    speeds: np.ndarray | None = None
    car: np.ndarray | None = None
    left_road: np.ndarray | None = None


def drive_alone(env: TrackEnv, learner, config: Config, rng: np.random.Generator,
                steps: int, keep_observations: bool = False) -> OwnDrive:
    """Let the learner drive ``steps`` car-steps alone (``loop.rollout_cars`` cars, ``env`` the
    first) and keep its class probabilities and doubt: the states its aggregation rollout will
    meet, without asking the expert anything."""
    fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
    outputs, frames, speeds, cars, left = [], [], [], [], []
    for count in fleet.batches(steps):
        observation = fleet.observe(count)
        outputs.append(learner.act(*observation))
        if keep_observations:
            frames.append(observation[0])
            speeds.append(observation[1])
            cars.extend(range(count))
        for k in range(count):
            left.append(fleet.step(k, outputs[-1].actions[k])[1])
    doubt = None if outputs[0].doubt is None else np.concatenate([o.doubt for o in outputs])
    drive = OwnDrive(np.concatenate([o.class_probs for o in outputs]), doubt)
    if keep_observations:
        drive.actions = np.concatenate([o.actions for o in outputs])
        drive.frames, drive.speeds = np.concatenate(frames), np.concatenate(speeds)
        drive.car, drive.left_road = np.array(cars), np.array(left, bool)
    return drive


def calibrated_threshold(scores: np.ndarray, query_rate: float) -> float:
    """The threshold that ``query_rate`` of ``scores`` exceed (their 1 - rate quantile): how the
    interactive algorithms set their hand-over rule before an iteration, on the learner's own
    drive (:func:`drive_alone`), so that a policy that is rarely unsafe still spends its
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
