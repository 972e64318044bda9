"""A drive of the learner alone (algorithms.rollout.drive_alone): its outputs at each state it
reached and, on request, what it saw there. Plain arrays, so that the learning layer (Q_risk,
learning.risk) and the algorithms read it alike."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SoloDrive:
    """The learner's outputs over the states it reaches driving alone
    (algorithms.rollout.drive_alone), one row per car-step in the order driven; with
    ``keep_observations``, also what it saw, which car drove, and whether that step left the
    road (the car then restarts)."""

    class_probs: np.ndarray
    doubt: np.ndarray | None
    actions: np.ndarray | None = None
    frames: np.ndarray | None = None
    speeds: np.ndarray | None = None
    car: np.ndarray | None = None
    left_road: np.ndarray | None = None
