"""The loop group (``conf/loop/``): Algorithm 1's settings, shared by every algorithm, with
each field documented where it is declared (config.schema holds the other groups and
:class:`~sdagger_cli.config.schema.Config`, which re-exports these names)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sdagger_cli.config.ranges import check_choice, check_ranges, ranged, unique
from sdagger_cli.config.world import cameras_subset
from sdagger_cli.errors import UserInputError

PROTOCOLS = ("paper", "calibrated", "budget", "budget_pool")
"""``loop.protocol``'s values (LoopConfig.protocol)."""

SELECTIONS = ("validation", "closed_loop", "last")
"""``loop.select``'s values: which pi_i the test tracks take (runs.select)."""


@dataclass
class LoopConfig:
    """Algorithm 1's loop (runs.loop): N iterations of T queries, the same for every algorithm."""

    algo: str = "selective"
    """Set by ``sdagger run --algo NAME``."""
    iterations: int = ranged(10, 1, 1000)
    """N, in [1, 1000]."""
    queries_per_iteration: int = ranged(320, 1, 1_000_000)
    """T: 10 batches of 32; in [1, 1e6]."""
    validation_samples: int = ranged(1000, 1, 1_000_000)
    """The pre-collected expert set for the weakness coefficients and the best pi_i; in
    [1, 1e6]."""
    test_tracks: list[str] = field(default_factory=lambda: ["test1", "test2", "test3"])
    """The paper's unseen test tracks: the best pi_i drives ``eval.samples`` steps on each.
    Each at most once (it keys summary.json)."""
    stress_tracks: list[str] = field(default_factory=list)
    """Ours, beyond the paper: unseen tracks harder than the training track (tracks/README.md,
    "stress suite"), on which the best pi_i drives ``stress_samples`` steps each at the end;
    the paper preset lists all of them. Each at most once."""
    stress_samples: int = ranged(8000, 1, 10_000_000)
    """Steps on each stress track, all cars together, in [eval.cars, 1e7]: with ``eval.cars``
    = 4, 2000 steps each, about 1.5 to 2 laps of a stress track per car, so that a clean lap
    is possible."""
    select: str = "validation"
    """Which pi_i the test tracks take (runs.select): ``validation``, the lowest validation l2
    (the paper's "best pi_i over the validation set"); ``closed_loop``, the lowest l2 driving
    alone on the train track; ``last``, pi_N. Every rule's pi_i is tested and recorded;
    this one is the run's headline."""
    warm_start: bool = True
    """Retrain pi_i from pi_{i-1} for retrain_epochs (true) or from a fresh network for
    train.epochs (false, ``experiment=paper`` since protocol 4: several times the cost)."""
    retrain_epochs: int = ranged(3, 1, 10000)
    """Warm-started epochs over D_i per iteration (pi_0 gets train.epochs); in [1, 10000]."""
    max_rollout_steps: int = ranged(32000, 1, 100_000_000)
    """Car-steps of all cars per iteration, in [1, 1e8]: a guard against a policy that is
    never unsafe, about 10x what an iteration needs under ``calibrated``. An iteration that
    ends on it is logged as ``capped`` in iterations.csv, summary.json and the report."""
    rollout_cars: int = ranged(4, 1, 256)
    """Cars driving side by side in the aggregation rollouts (one batched inference per step),
    decided in a fixed order (car 0, 1, ...), so the query budget is exact whatever the count;
    in [1, 256]."""
    protocol: str = "paper"
    """How the interactive algorithms decide to hand over. ``paper``: each one's own fixed rule
    (SafeDAgger and Selective SafeDAgger P(unsafe) > 0.5, EnsembleDAgger's doubt threshold);
    ``calibrated`` (our variant): before every iteration the threshold is set so that
    ``query_rate`` of the states pi_i reaches driving alone would be queried; ``budget`` and
    ``budget_pool`` (our variants, budget-matched gates, algorithms.budget): every round of an
    algorithm with a gate score spends exactly T, the gate choosing only which states, by a
    threshold re-estimated within the round (``budget``) or as the T highest-scoring states of
    a drive alone (``budget_pool``), over T / ``query_rate`` car-steps."""
    budget_fill: str = "tail"
    """``budget``: how a round whose gate has not spent T is filled. ``tail``: once no more
    car-steps of the horizon remain than labels, every state is queried, whatever its score;
    ``top`` (our variant): the round drives its whole horizon, and its highest-scoring states
    that were not queried are labelled after the drive, as ``budget_pool`` labels them (the
    expert never drove them), so that the gate chooses every label (algorithms.budget)."""
    query_rate: float = ranged(0.1, 0.0, 1.0, lo_open=True, hi_open=True)
    """``calibrated``: the share of pi_i's own states its rule is set to query; ``budget`` and
    ``budget_pool``: T over the car-steps of a round's horizon; in (0, 1)."""
    calibration_steps: int = ranged(1000, 1, 10_000_000)
    """Car-steps pi_i drives alone, no expert, before an iteration: to set the threshold
    under ``calibrated``, and for ThriftyDAgger under either protocol (``paper`` too); in
    [1, 1e7]."""
    query_cameras: list[str] = field(default_factory=lambda: ["front"])
    """A query labels one state: one sample per camera listed (each at most once)."""

    def validate(self) -> None:
        check_ranges("loop", self)
        check_choice("loop.protocol", self.protocol, PROTOCOLS)
        check_choice("loop.budget_fill", self.budget_fill, BUDGET_FILLS)
        check_choice("loop.select", self.select, SELECTIONS)
        cameras_subset("loop.query_cameras", self.query_cameras, allow_empty=False)
        for key in ("test_tracks", "stress_tracks", "query_cameras"):
            unique(f"loop.{key}", getattr(self, key))
        if self.protocol in ("budget", "budget_pool"):
            horizon = round_horizon(self.queries_per_iteration, self.query_rate)
            if horizon > self.max_rollout_steps:
                raise UserInputError(
                    f"config: loop.protocol={self.protocol} spends T over T / loop.query_rate = "
                    f"{horizon} car-steps, more than loop.max_rollout_steps "
                    f"({self.max_rollout_steps}); raise it or loop.query_rate")
        if self.protocol == "budget" and self.budget_fill == "top" and (
                self.query_cameras != ["front"]):
            raise UserInputError("config: loop.budget_fill=top labels the front-camera frames "
                                 "the learner saw; it takes loop.query_cameras=[front]")
        if self.protocol == "budget_pool" and self.query_cameras != ["front"]:
            raise UserInputError("config: loop.protocol=budget_pool labels the front-camera "
                                 "frames the learner saw; it takes loop.query_cameras=[front]")

BUDGET_FILLS = ("tail", "top")
"""``loop.budget_fill``'s values (LoopConfig.budget_fill)."""


def round_horizon(budget: int, query_rate: float) -> int:
    """H, the car-steps over which a budget-matched round spends ``budget`` labels
    (algorithms.budget): ceil(budget / query_rate), so that the gate queries ``query_rate`` of
    pi_i's states."""
    return max(budget, math.ceil(budget / query_rate - 1e-9))
