"""iterations.csv's row (runs.records): :class:`IterationRow` and its columns; the rules
within a row and between the rows of one run are runs.records.row_rules.

What an algorithm declares reaches its row one way (:func:`algorithm_columns`,
:meth:`IterationRow.place`), so that a new algorithm's record needs no change here: each key
``k`` of its ``Plan.log()``, each take-over rule ``r`` of ``Algorithm.rules`` as
``takeovers_r``, its hand-backs and its round's own columns. A name that is a fixed column
(``beta``, ``threshold``, ``takeovers_margin``, ...) fills it in the header's fixed place;
any other is kept, namespaced (``plan_k``, ``takeovers_r``, ``budget_*``), in
:attr:`IterationRow.extra`, after the fixed columns. Such a column holds integers, finite
numbers or one-line text (a logged bool is written, and read back, as 0 or 1)."""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any

from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES
from sdagger_cli.learning.figures import ClosedLoopEvaluation

REQUIRED_COLUMNS = ("iteration", "queries")
"""What a file must hold to be read at all; any other column may be absent (None)."""
TAKEOVER_PREFIX = "takeovers_"
"""An algorithm's take-over rule ``r`` (Algorithm.rules) is counted in column takeovers_r."""
PLAN_PREFIX = "plan_"
"""A key ``k`` of an algorithm's Plan.log() that is no fixed column is kept in column plan_k."""
EXTRA_COLUMN = re.compile(r"^(takeovers|plan|budget)_[a-z][a-z0-9_]{0,59}$")
"""The name of a column an algorithm or a budget-matched gate (budget_filled,
budget_threshold; algorithms.budget) declares (module docstring)."""
PLAN_COLUMNS = ("dominant", "allowable", "beta", "threshold", "handback_threshold",
                "risk_threshold", "risk_failures")
"""The fixed columns a Plan.log() key fills (the algorithms of this package log them)."""


def _value(kind: str, digits: int | None = None, default: Any = None, lo: float | None = 0,
           hi: float | None = None):
    """A column of ``kind`` (int, float, bool or str), rounded to ``digits`` on writing, its
    numbers within [lo, hi] (None: unbounded; an int's hi is :data:`MAX_COUNT`)."""
    return field(default=default, metadata={"kind": kind, "digits": digits, "lo": lo, "hi": hi})


def _per_class(prefix: str, classes: tuple[str, ...], kind: str, digits: int | None = None):
    """One column per class, ``<prefix><class>``, each >= 0."""
    return field(default_factory=dict, metadata={"prefix": prefix, "classes": classes,
                                                 "kind": kind, "digits": digits, "lo": 0,
                                                 "hi": None})


@dataclass
class IterationRow:
    """One iterations.csv row (module docstring). None: undefined, or absent from the file."""

    iteration: int = field(metadata={"kind": "int", "digits": None, "lo": 0, "hi": None})
    """0: the initial learner; i >= 1: aggregation round i and the pi_i trained after it."""
    queries: int = _value("int", default=0)
    """Expert labels added to the dataset this round (the budget T less ``detector_labels``,
    unless capped)."""
    detector_labels: int | None = _value("int", default=0)
    """``algo.detector=own_drive``: the expert labels of pi_{i-1}'s own drive, which its class
    head learned on (algorithms.detector) and this round's budget T paid for; else 0."""
    queries_by_class: dict[str, int | None] = _per_class("queries_", CLASS_NAMES, "int")
    """Per class at query time: the class that triggered the query (Selective's prediction),
    or, for an algorithm that does not classify, the state's true trajectory class."""
    queries_true: dict[str, int | None] = _per_class("queries_true_", CLASS_NAMES, "int")
    """Per true trajectory class of the queried state (Eq. multi-class, the expert's label)."""
    weakness: dict[str, float | None] = _per_class("weakness_", UNSAFE_CLASS_NAMES, "float", 6)
    """pi_i's weakness coefficient c_i per maneuver class on the validation set
    (Eq. class_weak)."""
    val_l2: dict[str, float | None] = _per_class("val_l2_", CLASS_NAMES, "float", 6)
    """pi_i's mean scaled l2 per class on the validation set (None: no samples)."""
    val_mean_l2: float | None = _value("float", 6)
    """pi_i's mean scaled l2 (Eq. l2_norm_metric) on the validation set: picks the best."""
    eval_mean_l2: float | None = _value("float", 6)
    """pi_i's mean scaled l2 driving alone on the train track (``eval.samples`` states)."""
    eval_l2_steering: float | None = _value("float", 6)
    """The steering part of eval_mean_l2: the mean scaled |steering error| (labels.scaled_parts);
    protocol 3 on."""
    eval_l2_speed: float | None = _value("float", 6)
    """The speed part of eval_mean_l2: the mean scaled |speed error|; protocol 3 on."""
    eval_mean_speed_ms: float | None = _value("float", 4)
    """pi_i's mean speed driving alone (its distance over its car-seconds); protocol 3 on."""
    eval_offroad_per_km: float | None = _value("float", 4)
    eval_mean_abs_lateral_m: float | None = _value("float", 4)
    eval_distance_m: float | None = _value("float", 2)
    val_unsafe_share: float | None = _value("float", 6, hi=1)
    """Share of validation samples with l2 > tau_safe."""
    eval_unsafe_share: float | None = _value("float", 6, hi=1)
    """Share of the states pi_i drives to alone with l2 > tau_safe."""
    detector_precision: float | None = _value("float", 6, hi=1)
    """The class head as an unsafe detector on pi_i's own drive (evaluate.detector_metrics)."""
    detector_recall: float | None = _value("float", 6, hi=1)
    detector_auroc: float | None = _value("float", 6, hi=1)
    expert_calls: int | None = _value("int", default=0)
    """Expert actions computed to decide only (not labelled, not executed)."""
    handovers: int | None = _value("int", default=0)
    """Changes of driver between consecutive steps of one car."""
    rollout_steps: int | None = _value("int", default=0)
    """Car-steps driven this round to spend the budget."""
    rollout_offroad_events: int | None = _value("int", default=0)
    capped: bool | None = _value("bool", default=False)
    """The round ended on ``loop.max_rollout_steps`` with queries unspent."""
    query_unsafe_share: float | None = _value("float", 6, hi=1)
    """Share of this round's queried states that were truly unsafe."""
    steps_per_query: float | None = _value("float", 3)
    dataset_size: int | None = _value("int", default=0)
    """|D_i|, samples (every camera) after this round."""
    wall_s: float | None = _value("float", 2)
    fit_loss: float | None = _value("float", 6)
    """pi_i's mean training loss (learning.model.multitask_loss: MAE of the normalised steering
    and speed) over the last epoch of its fit on D_i's fit split, its members' mean for an
    ensemble; a fit that failed shows here as a high value. None where pi_i was not fitted
    in this process (pi_0, from the shared start) and in records of before the column."""
    dominant: str | None = _value("str", default="")
    """Selective: the dominant classes of this round, ';'-joined."""
    allowable: str | None = _value("str", default="")
    """Selective: the allowable classes of this round, ';'-joined."""
    beta: float | None = _value("float", 6, hi=1)
    """DAgger: the round's mixing probability beta_i."""
    threshold: float | None = _value("float", 6)
    """The round's hand-over threshold (P(unsafe) or doubt); ThriftyDAgger: delta_h at the
    round's start (it is re-estimated after every episode)."""
    handback_threshold: float | None = _value("float", 6)
    """LazyDAgger: the discrepancy (scaled l2) below which the expert hands back;
    ThriftyDAgger: beta_r, the squared discrepancy (scaled l2 squared)."""
    risk_threshold: float | None = _value("float", 6)
    """ThriftyDAgger: beta_h at the round's start, the Q_risk below which the expert takes
    over."""
    risk_failures: int | None = _value("int")
    """ThriftyDAgger: steps of its Q_risk data that left the road (failures)."""
    takeovers_novelty: int | None = _value("int")
    """ThriftyDAgger: take-overs this round by its novelty rule (ensemble variance)."""
    takeovers_risk: int | None = _value("int")
    """ThriftyDAgger: take-overs this round by its risk rule (Q_risk), the state not novel."""
    takeovers_margin: int | None = _value("int")
    """HG-DAgger: take-overs this round because the car came too near the road edge."""
    takeovers_heading: int | None = _value("int")
    """HG-DAgger: take-overs this round because the car's course reaches the edge soon."""
    takeovers_classifier: int | None = _value("int")
    """LazyDAgger: take-overs this round by its discrepancy classifier (the class head)."""
    handbacks: int | None = _value("int")
    """Gated algorithms: steps at which the expert handed the car back this round."""
    extra: dict[str, Any] = field(default_factory=dict, metadata={"extra": True})
    """The columns an algorithm declares beyond these (module docstring), by name."""

    # ---------------------------------------------------------------- building

    @classmethod
    def build(cls, iteration: int, stats, info: dict, validation: dict,
              evaluation: ClosedLoopEvaluation,
              dataset_size: int, wall_s: float, detector_labels: int = 0,
              fit_loss: float | None = None) -> IterationRow:
        """A row from aggregation round ``iteration``'s ``stats`` (algorithms.rollout.CollectStats;
        None for row 0), ``info`` (the log of the algorithm's iteration plan), pi_i's
        validation report and closed-loop evaluation (learning.evaluate), the own-drive
        labels the round's budget paid for, and pi_i's training loss
        (learning.policy.fit_loss)."""
        if not isinstance(evaluation, ClosedLoopEvaluation):
            raise TypeError(f"a row's evaluation is a ClosedLoopEvaluation, not "
                            f"{type(evaluation).__name__}")
        per_class, detector = validation["per_class"], evaluation.detector
        row = cls(
            iteration=iteration,
            weakness={name: per_class[name]["weakness"] for name in UNSAFE_CLASS_NAMES},
            val_l2={name: per_class[name]["mean_l2"] for name in CLASS_NAMES},
            val_mean_l2=validation["mean_l2"],
            eval_mean_l2=evaluation.mean_l2,
            eval_l2_steering=evaluation.l2_steering,
            eval_l2_speed=evaluation.l2_speed,
            eval_mean_speed_ms=evaluation.mean_speed_ms,
            eval_offroad_per_km=evaluation.offroad_per_km,
            eval_mean_abs_lateral_m=evaluation.mean_abs_lateral_m,
            eval_distance_m=evaluation.distance_m,
            val_unsafe_share=validation["unsafe_share"],
            eval_unsafe_share=evaluation.unsafe_share,
            detector_precision=detector.precision,
            detector_recall=detector.recall,
            detector_auroc=detector.auroc,
            dataset_size=dataset_size,
            wall_s=wall_s,
            fit_loss=fit_loss,
        )
        row.place(algorithm_columns(info, stats))
        if stats is None:
            row.queries_by_class = dict.fromkeys(CLASS_NAMES, 0)
            row.queries_true = dict.fromkeys(CLASS_NAMES, 0)
            return row.rounded()
        row.queries = stats.queries
        row.detector_labels = detector_labels
        row.queries_by_class = dict(zip(CLASS_NAMES, stats.queries_by_class, strict=True))
        row.queries_true = dict(zip(CLASS_NAMES, stats.true_classes, strict=True))
        row.expert_calls = stats.expert_calls
        row.handovers = stats.handovers
        row.rollout_steps = stats.steps
        row.rollout_offroad_events = stats.offroad_events
        row.capped = stats.capped
        row.query_unsafe_share = stats.query_unsafe_share
        row.steps_per_query = stats.steps_per_query
        return row.rounded()

    def place(self, declared: dict[str, Any]) -> None:
        """An algorithm's declared columns (:func:`algorithm_columns`) into this row: one that
        is a fixed column fills it, in the header's fixed place; any other is kept in
        :attr:`extra`."""
        for column, value in declared.items():
            if column in COLUMN_KINDS:
                setattr(self, column, value)
            else:
                self.extra[column] = value

    def rounded(self) -> IterationRow:
        """The row as the CSV holds it: numbers rounded to their columns' digits, so a row
        built in memory equals the one read back on resume."""
        flat = {}
        for column, value in self.flat().items():
            if hasattr(value, "item") and not isinstance(value, int | float | str):
                value = value.item()  # a numpy scalar: the Python number it holds
            if column not in COLUMN_KINDS:  # an algorithm's own: as the CSV reads it back
                value = int(value) if isinstance(value, bool) else value
                kind, digits = ("float", EXTRA_DIGITS) if isinstance(value, float) else ("", 0)
            else:
                kind, digits = COLUMN_KINDS[column]
            if value is not None and kind == "float" and digits is not None:
                value = round(float(value), digits)
            flat[column] = value
        return IterationRow.from_flat(flat)

    # ---------------------------------------------------------------- flat form

    def flat(self) -> dict[str, Any]:
        """Column -> value, in the CSV's column order (None where undefined)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if "extra" in f.metadata:
                out.update(sorted(value.items()))
            elif "prefix" in f.metadata:
                for name in f.metadata["classes"]:
                    out[f.metadata["prefix"] + name] = value.get(name)
            else:
                out[f.name] = value
        return out

    @classmethod
    def from_flat(cls, flat: dict[str, Any]) -> IterationRow:
        """The inverse of :meth:`flat` (a column missing from ``flat`` becomes None)."""
        kwargs: dict[str, Any] = {}
        for f in fields(cls):
            if "extra" in f.metadata:
                kwargs[f.name] = {c: v for c, v in flat.items()
                                  if c not in COLUMN_KINDS and v is not None}
            elif "prefix" in f.metadata:
                kwargs[f.name] = {name: flat.get(f.metadata["prefix"] + name)
                                  for name in f.metadata["classes"]}
            else:
                kwargs[f.name] = flat.get(f.name)
        return cls(**kwargs)

    def value(self, column: str) -> Any:
        """One column's value by its CSV name (None where undefined or absent)."""
        plain = column in COLUMNS and "prefix" not in COLUMNS[column]  # a field's own name
        return getattr(self, column) if plain else self.flat().get(column)

    @property
    def spent(self) -> int:
        """The expert labels of this round's budget T: its queries and its own-drive labels
        (``detector_labels``; absent from a file of before the column: 0)."""
        return self.queries + (self.detector_labels or 0)


def algorithm_columns(info: dict[str, Any], stats) -> dict[str, Any]:
    """What an algorithm declares for its row, by column name: the one way its own figures
    reach iterations.csv (module docstring). Its plan's log (a key ``k`` in column ``k`` when
    it is one of :data:`PLAN_COLUMNS`, else ``plan_k``); and, for a round (``stats``, None for
    row 0), each take-over rule's count (``takeovers_r``), its hand-backs and the round's own
    columns (CollectStats.columns: a budget-matched gate's ``budget_*``)."""
    declared = {key if key in PLAN_COLUMNS else f"{PLAN_PREFIX}{key}": value
                for key, value in info.items()}
    if stats is not None:
        declared |= {f"{TAKEOVER_PREFIX}{rule}": count
                     for rule, count in stats.takeovers_by_rule.items()}
        declared["handbacks"] = stats.handbacks
        declared |= stats.columns
    return declared


def columns(rows: Iterable[IterationRow] = ()) -> list[str]:
    """iterations.csv's header, in order: the fixed columns, then the algorithm's own that
    ``rows`` hold (module docstring), A-Z."""
    extra = sorted({column for row in rows for column in row.extra})
    return [*IterationRow(iteration=0).flat(), *extra]


def _column_metadata() -> dict[str, dict[str, Any]]:
    """Column -> its field's metadata (kind, digits, lo, hi)."""
    out = {}
    for f in fields(IterationRow):
        if "extra" in f.metadata:
            continue
        if "prefix" in f.metadata:
            for name in f.metadata["classes"]:
                out[f.metadata["prefix"] + name] = f.metadata
        else:
            out[f.name] = f.metadata
    return out


COLUMNS = _column_metadata()
COLUMN_KINDS = {column: (meta["kind"], meta["digits"]) for column, meta in COLUMNS.items()}
"""Column -> (kind, digits): kind is int, float, bool or str."""
EXTRA_DIGITS = 6
"""The digits a float of an algorithm's own column keeps."""
CLASS_LISTS = ("dominant", "allowable")
"""The text columns: ';'-joined class names (labels.CLASS_NAMES), or empty."""


def _cell(value: Any, kind: str, digits: int | None) -> Any:
    if value is None:
        return ""
    if kind == "bool":
        return int(bool(value))
    if kind == "float" and digits is not None:
        return round(float(value), digits)
    return value
