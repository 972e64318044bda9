"""What passes between the rollout engine (algorithms.rollout) and an algorithm
(algorithms.base): the step an algorithm sees (:class:`StepView`), what it decides there
(:class:`Decision`), what it prepares before an iteration (:class:`Plan`), and what the engine
counts (:class:`CollectStats`; a drive alone is data.drives.SoloDrive). Plain data: no
geometry, no engine; an algorithm's file imports its vocabulary from here and its base class
from base."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from sdagger_cli.labels import CLASS_NAMES, SAFE, predicted_class
from sdagger_cli.learning.policy import PolicyOutput


class Streams(Protocol):
    """A run's seed streams by name and index (runs.seeds.SeedStreams), for what an algorithm
    draws beyond the rollout."""

    def numpy(self, name: str, index: int = 0) -> np.random.Generator: ...

    def torch(self, name: str, index: int = 0) -> torch.Generator: ...


class Watched(Protocol):
    """The car a step is of, as an expert watching it sees it (sim.env.TrackEnv)."""

    def edge_margin(self) -> tuple[float, float]: ...

    def tracking_error(self) -> tuple[float, float]: ...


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
                 car: Watched | None = None, expert_in_control: bool = False,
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
        reaches that edge; inf when it runs parallel; sim.env.TrackEnv.edge_margin): the
        safety margin an expert watching the car sees (HG-DAgger's gate). It counts as
        consulting the expert."""
        self._watched = True
        return self._car.edge_margin()

    def tracking_error(self) -> tuple[float, float]:
        """(lateral offset m, course error rad) of the car, signed as in sim/track.py
        (sim.env.TrackEnv.tracking_error): what an expert watching the car sees. It counts as
        consulting the expert."""
        self._watched = True
        return self._car.tracking_error()

    def expert_action(self) -> np.ndarray:
        if self._expert_action is None:
            self._expert_action = np.asarray(self._expert_fn(), np.float64)
        return self._expert_action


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
    columns: dict[str, int | float] = field(default_factory=dict)
    """What the round adds to its row beyond the fixed columns, by column name: a
    budget-matched gate's ``budget_filled`` and ``budget_threshold`` (algorithms.budget)."""

    @property
    def query_unsafe_share(self) -> float | None:
        """The share of queried states that were truly unsafe (Eq. l2_norm_metric)."""
        return 1.0 - self.true_classes[SAFE] / self.queries if self.queries else None

    @property
    def steps_per_query(self) -> float | None:
        return self.steps / self.queries if self.queries else None
