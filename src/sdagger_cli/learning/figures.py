"""What a closed-loop evaluation reports (learning.evaluate.evaluate_closed_loop), as typed
records: plain data, no torch, so that the run record (runs.records) and the report read the
same fields the evaluation wrote."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class DetectorFigures:
    """The class head as an unsafe detector over the states of one evaluation
    (learning.evaluate.detector_metrics); None where a figure is undefined."""

    precision: float | None
    recall: float | None
    auroc: float | None
    flagged_share: float | None


@dataclass
class ClosedLoopEvaluation:
    """One closed-loop evaluation (:func:`evaluate_closed_loop`): the policy drove alone on
    ``track`` for ``samples`` states; learning.evaluate's docstring defines each figure."""

    track: str
    samples: int
    cars: int
    mean_l2: float
    """Eq. l2_norm_metric over the visited states."""
    l2_steering: float
    """mean_l2's steering part (labels.scaled_parts)."""
    l2_speed: float
    unsafe_share: float
    """The share of the states with l2 > tau_safe."""
    per_class: dict[str, dict[str, Any]]
    """learning.evaluate.class_statistics over the states' maneuver classes (Eq. class_weak)."""
    detector: DetectorFigures
    mean_abs_steering_error_deg: float
    mean_abs_speed_error_ms: float
    mean_speed_ms: float
    offroad_events: int
    offroad_per_km: float | None
    mean_abs_lateral_m: float
    distance_m: float
    longest_stretch_m: float
    full_laps: int
    clean_laps: int
    full_lap_share: float | None
    wall_s: float
    states: dict[str, np.ndarray] | None = None
    """With ``keep_states`` (learning.evaluate.evaluate_closed_loop): per state x, y, l2 and
    unsafe (the paper's Fig. 3 draws them)."""

    def to_dict(self) -> dict[str, Any]:
        """Its JSON form (the states left out): every figure by name, the detector's nested."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name != "states"}
        out["detector"] = dataclasses.asdict(self.detector)
        return out

    @classmethod
    def from_dict(cls, saved: dict[str, Any]) -> ClosedLoopEvaluation:
        """The inverse of :meth:`to_dict`."""
        return cls(**{**saved, "detector": DetectorFigures(**saved["detector"])})
