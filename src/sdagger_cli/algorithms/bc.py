"""Behaviour cloning: the baseline without interaction. Each iteration adds T expert-driven
samples, collected exactly as D0 is (data.collect.collect_expert_data), so after N iterations it has
seen as many expert labels as the interactive algorithms (D0 plus N x T). The learner never
drives; each sample's class is the learner's trajectory class there (Eq. multi-class: its
action against the expert's label), as for DAgger's queries."""

from __future__ import annotations

import numpy as np

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.types import CollectStats
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.labels import CLASS_NAMES, trajectory_class


@register("bc", title="BC", rank=50)
class BehaviourCloning(Algorithm):
    def gather(self, plan, env, learner, expert, budget, rng, max_steps):
        samples = collect_expert_data(self.config, budget, rng, env=env, expert=expert)
        stats = CollectStats(queries=len(samples))
        predicted = learner.predict(samples).actions
        classes = trajectory_class(predicted, samples.actions, samples.classes,
                                   self.config.labels)
        counts = np.bincount(classes, minlength=len(CLASS_NAMES)).tolist()
        stats.queries_by_class = counts
        stats.true_classes = list(counts)
        return samples, stats

    def decide(self, step, plan):
        raise AssertionError("behaviour cloning never lets the learner drive")
