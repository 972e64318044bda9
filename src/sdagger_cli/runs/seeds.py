"""Seed streams by name: every random draw of a run comes from its own stream.

A stream is (seed, name, index): an iteration's rollout draws from ("collect", i), its fit from
("fit", i), the k-th test track's evaluation from ("test", k). Streams are independent, so a
resumed run draws exactly what the uninterrupted one would have, and nothing but the run's
files needs saving.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

STREAMS = {"d0": 0, "validation": 1, "pi0": 2, "eval0": 3, "collect": 4, "fit": 5, "eval": 6,
           "test": 7, "init": 8, "calibrate": 9, "stress": 10, "risk": 11,
           "detector": 12}
"""Stream name -> its id in the SeedSequence spawn key. Append-only: a new stream takes the
next free id; an id is never renumbered or reused, which would change every seed's results."""


def seed_stream(seed: int, name: str, index: int = 0) -> np.random.SeedSequence:
    """The reproducible seed sequence of stream ``name`` (an iteration, a track's index...)."""
    return np.random.SeedSequence(seed, spawn_key=(STREAMS[name], index))


def numpy_rng(seed: int, name: str, index: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed_stream(seed, name, index))


def torch_rng(seed: int, name: str, index: int = 0) -> torch.Generator:
    state = seed_stream(seed, name, index).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state >> np.uint64(1)))


@dataclass(frozen=True)
class SeedStreams:
    """One seed's streams, by name and index: what a run draws from, and hands to what it
    runs (an algorithm's own training, algorithms.base.Algorithm.start_run)."""

    seed: int

    def numpy(self, name: str, index: int = 0) -> np.random.Generator:
        return numpy_rng(self.seed, name, index)

    def torch(self, name: str, index: int = 0) -> torch.Generator:
        return torch_rng(self.seed, name, index)
