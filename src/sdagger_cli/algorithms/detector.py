"""The unsafe detector trained where it is used (issue 23): ``algo.detector=own_drive``.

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
better once it has a few hundred labels (docs/results.md).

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

import numpy as np
import torch

from sdagger_cli.algorithms.base import Algorithm, Decision, EmptyParams, Plan, StepView
from sdagger_cli.algorithms.rollout import collect
from sdagger_cli.config.schema import Config
from sdagger_cli.data.samples import Samples
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import trajectory_class
from sdagger_cli.learning.policy import GatedPolicy, Policy
from sdagger_cli.learning.train import fit_class_loss, train_policy
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert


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


def check_detector(algorithm: Algorithm, config: Config) -> None:
    """An own drive's labels leave the round some of its budget: fewer than T."""
    params = algorithm.own_drive_detector()
    labels = params.detector_labels if params else 0
    if labels >= config.loop.queries_per_iteration:
        raise UserInputError(
            f"config: algo.detector_labels ({labels}) must be fewer than "
            f"loop.queries_per_iteration ({config.loop.queries_per_iteration}): an own drive's "
            "labels are charged to the next round's budget")
