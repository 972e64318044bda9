"""The unsafe detector trained where it is used: ``algo.detector=own_drive``.

SafeDAgger's safety network (Zhang and Cho 2017) and the paper's classifier predict where *the
policy* fails. Under ``algo.detector=holdout`` (the default, the paper's reading) the class head
learns on D_i's held-out split (learning.train): where pi_i fails on the expert's own states.
The states the gate meets are the learner's, and there that head ranks them near chance.

Under ``algo.detector=own_drive`` (SafeDAgger, Selective SafeDAgger), after pi_i is trained
(pi_0 included), and before the round it gates:

1. pi_i drives alone on the train track from the seed stream ("detector", i), and the expert
   labels ``algo.detector_labels`` of the states it visits, one in every ``algo.detector_stride``
   car-steps (consecutive frames are near-duplicates, so a stride spreads the labels over the
   track), with the front camera, what the policy sees (:func:`label_own_drive`, through the one
   rollout loop). These labels are queries: they are charged to round i + 1's budget T (its
   row's ``detector_labels``; the rollout then spends T minus them). They are kept apart from
   D_i, as SafeDAgger keeps its safety set apart: the policy never trains on them.
2. pi_i's class head is retrained (trunk and regression heads frozen, from its held-out-trained
   weights, ``algo.detector_epochs`` at ``algo.detector_lr``) on every drive so far, each state
   labelled by Eq. multi-class with pi_i's own prediction (:func:`retrain_class_head`). The
   expert's label does not depend on the policy, so earlier drives need no new labels.

Under ``algo.detector_network=dedicated`` (a named variant) step 2 instead trains a dedicated
safety network: a copy of pi_i's whole network, trunk included, trained end to end on the class
loss alone on the same relabelled drives (:func:`train_dedicated_detector`). pi_i drives; the
copy's class probabilities gate it (learning.policy.GatedPolicy, saved as ``detector.pt``
beside pi_i). Zhang and Cho's safety network reads the primary policy's features, as the
default shared head (``shared_head``) does; on pi_0's own drives the dedicated copy ranks
better once it has a few hundred labels (docs/archive/protocol-2.md).

pi_N, which no round follows, does not drive: its head is retrained on the drives of
pi_0..pi_{N-1}, so N rounds spend N x T labels in all. The drives are kept in the run's
``detector_data/`` (runs.rundir), one shard per drive, so a resumed run retrains exactly as
the uninterrupted one (runs.loop keeps them and names the seed streams). The per-iteration
AUROC (iterations.csv's ``detector_auroc``) is measured on pi_i's evaluation drive (stream
"eval"), which never trains it.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sdagger_cli.algorithms.base import Algorithm, EmptyParams, LearnerParams
from sdagger_cli.algorithms.rollout import collect
from sdagger_cli.algorithms.types import Decision, Plan, StepView, Streams
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged
from sdagger_cli.config.schema import Config
from sdagger_cli.data.samples import Samples
from sdagger_cli.data.store import Dataset
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import trajectory_class
from sdagger_cli.learning.evaluate import validation_report
from sdagger_cli.learning.policy import GatedPolicy, Policy
from sdagger_cli.learning.train import fit_class_loss, train_policy
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env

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
    (learning.train); own_drive (a named variant): also on expert-labelled drives of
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
        check_choice("algo.detector", self.detector, DETECTORS)
        check_choice("algo.detector_network", self.detector_network, DETECTOR_NETWORKS)


def own_drive_params(algorithm: Algorithm) -> DetectorParams | None:
    """An algorithm's parameters when its class head learns on its own drives after every fit
    (``algo.detector=own_drive``); None when it learns on D_i's held-out split only (every
    algorithm without :class:`DetectorParams`, and ``holdout``)."""
    params = algorithm.params
    if isinstance(params, DetectorParams) and params.detector == "own_drive":
        return params
    return None


class _LabelEveryKth(Algorithm):
    """The learner drives alone; each car is queried every ``stride``-th of its own steps, the
    cars' phases staggered by stride / cars, so that the labels come from every car and spread
    along the track: an own drive's labels. (A count over all cars in the rollout's order
    would, with 4 cars and an even stride, only ever label cars 0 and 2.)"""

    name = "own_drive"

    def __init__(self, config: Config, stride: int):
        super().__init__(config, EmptyParams())
        self.stride, self.cars = stride, config.loop.rollout_cars
        self._steps: dict[int, int] = {}  # per car (by identity): its steps so far, phased

    def decide(self, step: StepView, plan: Plan) -> Decision:
        car = step.car_id
        if car not in self._steps:
            self._steps[car] = -(len(self._steps) * self.stride // self.cars)
        query = self._steps[car] % self.stride == 0
        self._steps[car] += 1
        return Decision(expert_drives=False, query=query)


def own_drive_steps(labels: int, stride: int, cars: int) -> int:
    """The car-steps :func:`label_own_drive` may drive: every car queried once in ``stride``
    of its steps after a phase below ``stride``, so ``labels`` labels take at most
    labels * stride + cars * stride car-steps."""
    return (labels + cars) * stride


def label_own_drive(learner: Policy, env: TrackEnv, expert: Expert, config: Config,
                    rng: np.random.Generator, labels: int, stride: int = 1) -> Samples:
    """``labels`` front-camera samples of the states ``learner`` drives to alone on ``env``'s
    track (``loop.rollout_cars`` cars), each car labelled once in every ``stride`` of its
    steps (:class:`_LabelEveryKth`), each label the expert's."""
    front = dataclasses.replace(config, loop=dataclasses.replace(config.loop,
                                                                 query_cameras=["front"]))
    samples, _ = collect(_LabelEveryKth(front, stride), Plan(), env, learner, expert, labels,
                         rng, own_drive_steps(labels, stride, config.loop.rollout_cars))
    return samples


def retrain_class_head(learner: Policy, drives: Samples, config: Config, generator,
                       epochs: int, lr: float) -> Policy:
    """A copy of ``learner`` whose class head alone is retrained on ``drives`` for ``epochs``
    at learning rate ``lr``, each state labelled by Eq. multi-class with ``learner``'s own
    prediction (learning.train's class-head fit, with no regression epoch)."""
    no_fit = dataclasses.replace(config, train=dataclasses.replace(
        config.train, epochs=0, class_epochs=epochs, class_lr=lr))
    policy = train_policy(drives, no_fit, generator, init=learner,
                          class_rows=np.arange(len(drives))).policy
    policy.config = learner.config
    return policy


def train_dedicated_detector(learner: Policy, drives: Samples, config: Config,
                             generator: torch.Generator, epochs: int, lr: float) -> GatedPolicy:
    """``learner`` gated by a dedicated safety network: a copy of its whole network trained
    end to end (fp32, no augmentation, NAdam at ``lr``, ``train.batch_size``) for ``epochs`` on
    the class loss alone over ``drives``, each state labelled by Eq. multi-class with
    ``learner``'s own prediction."""
    detector = copy.deepcopy(learner)
    classes = torch.from_numpy(trajectory_class(learner.predict(drives).actions, drives.actions,
                                                drives.classes, config.labels))
    fit_class_loss(detector, drives, classes, config.train.batch_size, generator, epochs, lr,
                   config.train.last_batch)
    return GatedPolicy(learner, detector)


class OwnDriveDetector:
    """``algo.detector=own_drive`` (module docstring): the run's own drives, kept as one
    ``detector_data/`` shard per drive (the drive after pi_i's fit is shard i), and the step
    after every fit."""

    def __init__(self, config: Config, params: DetectorParams, store: Path, streams: Streams,
                 rows: int):
        """``store``: the run's ``detector_data/`` folder; ``streams``: the run's seed streams
        (runs.seeds); ``rows``: the committed rows, whose learners' drives are kept (a killed
        run's partial one is dropped)."""
        self.config, self.params, self.streams = config, params, streams
        self.drives = Dataset(store, rows)
        self.drives.truncate(rows)
        self._env = self._expert = None

    def charged(self, iteration: int) -> int:
        """The labels round ``iteration``'s budget paid for: pi_{iteration-1}'s drive."""
        return self.params.detector_labels if iteration >= 1 else 0

    def report(self, learner) -> dict:
        """``learner``'s report on every drive so far, each state labelled by the expert
        (learning.evaluate.validation_report)."""
        return validation_report(learner, self.drives.samples, self.config.labels)

    def after_fit(self, learner, iteration: int):
        """pi_i drives (unless i = N), then its detector is retrained on every drive."""
        params = self.params
        if iteration < self.config.loop.iterations:
            if self._env is None:
                self._env = make_env("train", self.config)
                self._expert = Expert(self._env.track, self.config.expert)
            drive = label_own_drive(learner, self._env, self._expert, self.config,
                                    self.streams.numpy("detector", iteration),
                                    params.detector_labels, params.detector_stride)
            self.drives.append(drive, f"pi_{iteration}")
        fit = (train_dedicated_detector if params.detector_network == "dedicated"
               else retrain_class_head)
        return fit(learner, self.drives.samples, self.config,
                   self.streams.torch("detector", iteration), params.detector_epochs,
                   params.detector_lr)


class DetectorGated(Algorithm):
    """An algorithm gated by the class head as an unsafe detector (SafeDAgger, Selective
    SafeDAgger), whose ``algo.detector`` says where that head learns. Under ``own_drive`` the
    run's hooks (base.Algorithm) carry its :class:`OwnDriveDetector`: it starts with the run,
    retrains the detector after every fit, and charges each drive's labels to the next
    round's budget; under ``holdout`` they are the defaults."""

    gates_on_class_head = True
    own_drives: OwnDriveDetector | None = None
    """Under ``algo.detector=own_drive``, from :meth:`start_run` on; else None."""

    def check_settings(self) -> None:
        """An own drive's labels leave the round some of its budget: fewer than T."""
        params, budget = own_drive_params(self), self.config.loop.queries_per_iteration
        if params is not None and params.detector_labels >= budget:
            raise UserInputError(
                f"config: algo.detector_labels ({params.detector_labels}) must be fewer than "
                f"loop.queries_per_iteration ({budget}): an own drive's labels are charged to "
                "the next round's budget")

    def start_run(self, store: Path, streams: Streams, rows: int) -> None:
        params = own_drive_params(self)
        self.own_drives = (None if params is None else
                           OwnDriveDetector(self.config, params, store, streams, rows))

    def after_fit(self, learner, iteration: int):
        if self.own_drives is None:
            return learner
        return self.own_drives.after_fit(learner, iteration)

    def labels_charged(self, iteration: int) -> int:
        return 0 if self.own_drives is None else self.own_drives.charged(iteration)
