"""Behaviour cloning: the baseline without interaction. Each iteration adds T expert-driven
samples, collected exactly as D0 is (dataset.collect_expert_data), so after N iterations it has
seen as many expert labels as the interactive algorithms (D0 plus N x T)."""

from __future__ import annotations

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Algorithm, CollectStats
from sdagger_cli.dataset import collect_expert_data
from sdagger_cli.labels import CLASS_NAMES


@register("bc")
class BehaviourCloning(Algorithm):
    def collect(self, env, learner, budget, iteration, rng, max_steps):
        samples = collect_expert_data(self.config, budget, rng, env=env)
        stats = CollectStats(queries=len(samples))
        counts = [int((samples.classes == i).sum()) for i in range(len(CLASS_NAMES))]
        stats.queries_by_class = counts
        stats.true_classes = list(counts)
        return samples, stats

    def decide(self, step):
        raise AssertionError("behaviour cloning never lets the learner drive")
