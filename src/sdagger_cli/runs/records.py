"""The run record: the one schema of ``iterations.csv`` and ``summary.json``.

:class:`IterationRow` is the only definition of an iterations.csv row. The runner builds one
per iteration (:meth:`IterationRow.build`) and writes them (:func:`write_iterations`), the
report reads them back (:func:`read_iterations`), and the tests build their fixtures from it,
so a column added here appears in all three. Row 0 is pi_0's (or the algorithm's initial
learner's): no aggregation yet, its queries all 0. Row i >= 1 is aggregation round i (its
queries and rollout bookkeeping) and the policy pi_i trained after it (its validation report
and closed-loop evaluation on the train track).

Per-class fields are dicts by class name; in the CSV each becomes one column per class,
``<prefix><class>`` (``queries_LL``, ``val_l2_safe``...). Numbers are rounded on writing to
each field's ``digits``; an undefined value (a class with no samples, a ratio over zero
queries) is written empty and read back as None, as is a column an older file lacks.

This module is also the one schema both files are checked against, by the writer before it
writes and by the reader (the report, ``--resume``) before anything is used: every column's
kind and range (:class:`IterationRow`'s field metadata), every key of summary.json
(:data:`SUMMARY`), and the cross-field rules (:func:`check_rows`, :func:`check_run`): rows
0..N in order, per-class counts that sum to their totals, queries within the budget, a best
iteration that is the run's lowest val_mean_l2, a summary that is its rows' sums, and what the
run's config.yaml says (:class:`RunFacts`). Every violation is one UserInputError line naming
the file and the field.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sdagger_cli.config.load import (  # noqa: F401 (the report's)
    config_differences,
    flat_config,
    recorded_config,
)
from sdagger_cli.config.schema import RUN_ONLY_KEYS, SELECTIONS
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json, atomic_write_text, read_bounded
from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES

REQUIRED_COLUMNS = ("iteration", "queries")
TAKEOVER_PREFIX = "takeovers_"
"""An algorithm's take-over rule ``r`` (Algorithm.rules) is counted in column takeovers_r."""
"""What a file must hold to be read at all; any other column may be absent (None)."""
MAX_RECORD_BYTES = 16 << 20
"""An iterations.csv or summary.json is a few KiB; one over 16 MiB is refused unread."""
MAX_COUNT = 10**12
"""The largest count a record may hold (queries, steps, samples): far above any real run."""


class RecordInvalid(RuntimeError):
    """The writer built a record its own schema refuses: a bug, never the user's input."""


def _read_record(path: Path, what: str) -> str:
    """A record file's text: refused in one line when it is not a file, too big (checked
    before reading) or not UTF-8 text."""
    data = read_bounded(path, MAX_RECORD_BYTES, what)
    try:
        return data.decode("utf-8-sig")  # a byte-order mark (a spreadsheet's save) is no data
    except UnicodeDecodeError:
        raise UserInputError(f"{path}: not {what} (not UTF-8 text)") from None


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

    # ---------------------------------------------------------------- building

    @classmethod
    def build(cls, iteration: int, stats, info: dict, validation: dict, evaluation: dict,
              dataset_size: int, wall_s: float, detector_labels: int = 0) -> IterationRow:
        """A row from aggregation round ``iteration``'s ``stats`` (algorithms.rollout.CollectStats;
        None for row 0), ``info`` (the log of the algorithm's iteration plan), pi_i's
        validation report and closed-loop evaluation (learning.evaluate), and the own-drive
        labels the round's budget paid for."""
        per_class, detector = validation["per_class"], evaluation["detector"]
        row = cls(
            iteration=iteration,
            weakness={name: per_class[name]["weakness"] for name in UNSAFE_CLASS_NAMES},
            val_l2={name: per_class[name]["mean_l2"] for name in CLASS_NAMES},
            val_mean_l2=validation["mean_l2"],
            eval_mean_l2=evaluation["mean_l2"],
            eval_l2_steering=evaluation["l2_steering"],
            eval_l2_speed=evaluation["l2_speed"],
            eval_mean_speed_ms=evaluation["mean_speed_ms"],
            eval_offroad_per_km=evaluation["offroad_per_km"],
            eval_mean_abs_lateral_m=evaluation["mean_abs_lateral_m"],
            eval_distance_m=evaluation["distance_m"],
            val_unsafe_share=validation["unsafe_share"],
            eval_unsafe_share=evaluation["unsafe_share"],
            detector_precision=detector["precision"],
            detector_recall=detector["recall"],
            detector_auroc=detector["auroc"],
            dataset_size=dataset_size,
            wall_s=wall_s,
            dominant=info.get("dominant", ""),
            allowable=info.get("allowable", ""),
            beta=info.get("beta"),
            threshold=info.get("threshold"),
            handback_threshold=info.get("handback_threshold"),
            risk_threshold=info.get("risk_threshold"),
            risk_failures=info.get("risk_failures"),
        )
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
        for rule, count in stats.takeovers_by_rule.items():
            column = f"{TAKEOVER_PREFIX}{rule}"
            if column not in COLUMN_KINDS:
                raise ValueError(f"take-over rule {rule!r} has no column {column} in "
                                 "IterationRow")
            setattr(row, column, count)
        row.handbacks = stats.handbacks
        return row.rounded()

    def rounded(self) -> IterationRow:
        """The row as the CSV holds it: numbers rounded to their columns' digits, so a row
        built in memory equals the one read back on resume."""
        flat = {}
        for column, value in self.flat().items():
            kind, digits = COLUMN_KINDS[column]
            if hasattr(value, "item") and not isinstance(value, int | float | str):
                value = value.item()  # a numpy scalar: the Python number it holds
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
            if "prefix" in f.metadata:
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
            if "prefix" in f.metadata:
                kwargs[f.name] = {name: flat.get(f.metadata["prefix"] + name)
                                  for name in f.metadata["classes"]}
            else:
                kwargs[f.name] = flat.get(f.name)
        return cls(**kwargs)

    def value(self, column: str) -> Any:
        """One column's value by its CSV name (None where undefined or absent)."""
        return self.flat().get(column)

    @property
    def spent(self) -> int:
        """The expert labels of this round's budget T: its queries and its own-drive labels
        (``detector_labels``; absent from a file of before the column: 0)."""
        return self.queries + (self.detector_labels or 0)


def columns() -> list[str]:
    """iterations.csv's header, in order."""
    return list(IterationRow(iteration=0).flat())


def _column_metadata() -> dict[str, dict[str, Any]]:
    """Column -> its field's metadata (kind, digits, lo, hi)."""
    out = {}
    for f in fields(IterationRow):
        if "prefix" in f.metadata:
            for name in f.metadata["classes"]:
                out[f.metadata["prefix"] + name] = f.metadata
        else:
            out[f.name] = f.metadata
    return out


COLUMNS = _column_metadata()
COLUMN_KINDS = {column: (meta["kind"], meta["digits"]) for column, meta in COLUMNS.items()}
"""Column -> (kind, digits): kind is int, float, bool or str."""
CLASS_LISTS = ("dominant", "allowable")
"""The text columns: ';'-joined class names (labels.CLASS_NAMES), or empty."""


# ------------------------------------------------------------------- the value checks


def _shown(value: Any) -> str:
    """A value as a message shows it: a JSON kind for containers, a short repr otherwise."""
    text = repr(value)
    if len(text) <= 60:
        return text
    return f"a JSON {_json_kind(value)}" if isinstance(value, dict | list) else text[:40] + "..."


def check_number(value: Any, kind: str, key: str, where: str, lo: float | None = 0,
                 hi: float | None = None, null: bool = False) -> None:
    """``value`` is an ``int`` (no bool) or a finite ``float`` (an int too) within [lo, hi];
    None only where ``null`` (undefined). One UserInputError line otherwise."""
    if value is None:
        if null:
            return
        raise UserInputError(f"{where}: {key} is null, expected a number")
    want = "an integer" if kind == "int" else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float) or (
            kind == "int" and not isinstance(value, int)):
        raise UserInputError(f"{where}: {key} is not {want}: {_shown(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise UserInputError(f"{where}: {key} is not a finite number: {value!r}")
    if hi is None and kind == "int":
        hi = MAX_COUNT
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        bounds = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
        raise UserInputError(f"{where}: {key} is {_shown(value)}, outside {bounds}")


_NAME = re.compile(r"^[^\x00-\x1f\x7f]{1,200}$")
"""A name from a record (a track): printable, one line, at most 200 characters."""


def _check_name(name: Any, key: str, where: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise UserInputError(f"{where}: {key} has a key that is not a plain name: "
                             f"{_shown(name)}")


@dataclass(frozen=True)
class Num:
    """A number (:func:`check_number`)."""

    kind: str = "float"
    lo: float | None = 0.0
    hi: float | None = None
    null: bool = False

    def check(self, value: Any, key: str, where: str) -> None:
        check_number(value, self.kind, key, where, self.lo, self.hi, self.null)


@dataclass(frozen=True)
class Text:
    """A one-line name (the algorithm, the protocol)."""

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, str) or not _NAME.match(value):
            raise UserInputError(f"{where}: {key} is not a one-line name: {_shown(value)}")


@dataclass(frozen=True)
class Flag:
    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, bool):
            raise UserInputError(f"{where}: {key} is not true or false: {_shown(value)}")


@dataclass(frozen=True)
class ListOf:
    item: Any

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, list):
            raise UserInputError(f"{where}: {key} is not a JSON array: {_shown(value)}")
        for i, item in enumerate(value):
            self.item.check(item, f"{key}[{i}]", where)


@dataclass(frozen=True)
class MapOf:
    """An object of name -> ``item`` (tracks)."""

    item: Any

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, dict):
            raise UserInputError(f"{where}: {key} is not a JSON object: {_shown(value)}")
        for name, item in value.items():
            _check_name(name, key, where)
            self.item.check(item, f"{key}.{name}", where)


@dataclass(frozen=True, eq=False)
class Obj:
    """An object with exactly these keys (those in ``optional`` may be absent)."""

    keys: dict[str, Any]
    optional: tuple[str, ...] = ()

    def check(self, value: Any, key: str, where: str) -> None:
        prefix = f"{key}." if key else ""
        if not isinstance(value, dict):
            raise UserInputError(f"{where}: {key or 'the file'} is not a JSON object: "
                                 f"{_shown(value)}")
        for name in value:
            if name not in self.keys:
                _check_name(name, key or "the file", where)
                raise UserInputError(f"{where}: unknown key {prefix}{name} (not one "
                                     "`sdagger run` writes)")
        for name, spec in self.keys.items():
            if name in value:
                spec.check(value[name], prefix + name, where)
        for name in self.keys:
            if name not in value and name not in self.optional:
                raise UserInputError(f"{where}: no key {prefix}{name}")


# ----------------------------------------------------------------- iterations.csv


def _cell(value: Any, kind: str, digits: int | None) -> Any:
    if value is None:
        return ""
    if kind == "bool":
        return int(bool(value))
    if kind == "float" and digits is not None:
        return round(float(value), digits)
    return value


def _check_values(row: IterationRow, where: str) -> None:
    """Every column of one row: its kind, range and finiteness (None: undefined)."""
    for column, value in row.flat().items():
        meta = COLUMNS[column]
        key = f"column {column!r}"
        kind = meta["kind"]
        if kind == "str":
            if value is None:
                continue
            if not isinstance(value, str):
                raise UserInputError(f"{where}: {key} is not text: {_shown(value)}")
            unknown = [name for name in value.split(";") if value and name not in CLASS_NAMES]
            if unknown:
                raise UserInputError(f"{where}: {key} holds {_shown(unknown[0])}, not a class "
                                     f"name ({', '.join(CLASS_NAMES)}, ';'-joined)")
        elif kind == "bool":
            if value is not None and not isinstance(value, bool):
                raise UserInputError(f"{where}: {key} is not 0 or 1: {_shown(value)}")
        else:
            check_number(value, kind, key, where, meta["lo"], meta["hi"],
                         null=column not in REQUIRED_COLUMNS)


def _close(a: float, b: float, digits: int) -> bool:
    """Equal up to rounding to ``digits`` (the file's precision)."""
    return abs(a - b) <= 0.5 * 10.0 ** -digits + 1e-9


def _check_row(row: IterationRow, where: str) -> None:
    """One row: its values, and the rules between its columns."""
    _check_values(row, where)
    for prefix, counts in (("queries_", row.queries_by_class),
                           ("queries_true_", row.queries_true)):
        known = [v for v in counts.values() if v is not None]
        if known and len(known) != len(counts):
            empty = next(name for name, v in counts.items() if v is None)
            raise UserInputError(f"{where}: column {prefix + empty!r} is empty but other "
                                 f"{prefix}<class> columns are not")
        if known and sum(known) != row.queries:
            raise UserInputError(f"{where}: columns {prefix}<class> sum to {sum(known)}, but "
                                 f"column 'queries' is {row.queries}")
    if row.iteration == 0:
        for column in ("queries", "expert_calls", "handovers", "rollout_steps",
                       "rollout_offroad_events"):
            if row.value(column):
                raise UserInputError(f"{where}: column {column!r} is {row.value(column)} in "
                                     "row 0 (the initial learner: no aggregation round)")
        if row.capped:
            raise UserInputError(f"{where}: column 'capped' is 1 in row 0 (the initial "
                                 "learner: no aggregation round)")
    steps = row.rollout_steps
    for column in ("handovers", "rollout_offroad_events"):
        value = row.value(column)
        if value is not None and steps is not None and value > steps:
            raise UserInputError(f"{where}: column {column!r} is {value}, more than the "
                                 f"round's rollout_steps ({steps})")
    for column, value, digits in (
            ("query_unsafe_share", None if row.queries_true["safe"] is None or not row.queries
             else 1 - row.queries_true["safe"] / row.queries, 6),
            ("steps_per_query", None if steps is None or not row.queries
             else steps / row.queries, 3)):
        recorded = row.value(column)
        if row.queries == 0 and recorded is not None:
            raise UserInputError(f"{where}: column {column!r} is {recorded} in a round "
                                 "without queries (undefined: empty)")
        if recorded is not None and value is not None and not _close(recorded, value, digits):
            raise UserInputError(f"{where}: column {column!r} is {recorded}, but the row's "
                                 f"counts give {round(value, digits)}")


def check_rows(rows: list[IterationRow], where: Callable[[int], str]) -> None:
    """Rows 0, 1, ..., N in order, each valid (:func:`_check_row`), |D_i| never shrinking;
    ``where(i)`` names row i in a message (the file and its line)."""
    if not rows:
        raise UserInputError(f"{where(0).rsplit(' line ', 1)[0]}: no iteration rows")
    for i, row in enumerate(rows):
        if row.iteration != i:
            raise UserInputError(f"{where(i)}: iteration {row.iteration} where iteration {i} "
                                 "belongs (rows must be iterations 0, 1, ..., N in order)")
        _check_row(row, where(i))
        before = rows[i - 1].dataset_size if i else None
        if before is not None and row.dataset_size is not None and row.dataset_size < before:
            raise UserInputError(f"{where(i)}: column 'dataset_size' is {row.dataset_size}, "
                                 f"less than the row before ({before}): D_i only grows")


def write_iterations(path: Path, rows: list[IterationRow]) -> None:
    """iterations.csv, atomically: the header of :func:`columns`, one line per row; rows the
    schema refuses (:func:`check_rows`) are never written."""
    try:
        check_rows(rows, lambda i: f"{path} row {i}")
    except UserInputError as error:
        raise RecordInvalid(str(error)) from None
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns(), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({column: _cell(value, *COLUMN_KINDS[column])
                         for column, value in row.flat().items()})
    atomic_write_text(path, buffer.getvalue())


def _parse(text: str, column: str, where: str) -> Any:
    kind, _ = COLUMN_KINDS[column]
    text = text.strip()
    if kind == "str":
        return text
    if text == "":
        if column in REQUIRED_COLUMNS:
            raise UserInputError(f"{where}: column {column!r} is empty")
        return None
    try:
        value = float(text)
    except ValueError:
        raise UserInputError(
            f"{where}: column {column!r} is not a number: {_short(text)}"
        ) from None
    if not math.isfinite(value):  # the writer writes an undefined value empty, never nan
        raise UserInputError(f"{where}: column {column!r} is not a finite number: "
                             f"{_short(text)}")
    if kind in ("int", "bool"):
        if value != int(value):
            raise UserInputError(f"{where}: column {column!r} is not an integer: {_short(text)}")
        if kind == "bool" and value not in (0, 1):
            raise UserInputError(f"{where}: column {column!r} is not 0 or 1: {_short(text)}")
        return bool(value) if kind == "bool" else int(value)
    return value


def read_iterations(path: Path) -> list[IterationRow]:
    """The rows of an iterations.csv, checked against the schema (:func:`check_rows`); each
    mistake is one UserInputError line naming the file, the line and the column. A column of
    :func:`columns` the file lacks (an older runner's) reads as None; any other is refused."""
    path = Path(path)
    text = _read_record(path, "a text CSV file")
    rows: list[IterationRow] = []
    lines: list[int] = []
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if not reader.fieldnames:
            raise UserInputError(f"{path}: empty CSV, expected a header row")
        header = [name.strip() for name in reader.fieldnames]
        reader.fieldnames = header
        absent = [name for name in REQUIRED_COLUMNS if name not in header]
        if absent:
            raise UserInputError(f"{path}: no column {', '.join(absent)} in the header")
        twice = next((name for i, name in enumerate(header) if name in header[:i]), None)
        if twice is not None:
            raise UserInputError(f"{path}: column {_short(twice)} appears twice in the header")
        unknown = next((name for name in header if name not in COLUMN_KINDS), None)
        if unknown is not None:
            raise UserInputError(f"{path}: unknown column {_short(unknown)} in the header (not "
                                 "one `sdagger run` writes)")
        for record in reader:
            where = f"{path} line {reader.line_num}"
            if None in record or any(value is None for value in record.values()):
                raise UserInputError(f"{where}: wrong number of fields")
            row = IterationRow.from_flat({c: _parse(record[c], c, where) for c in header})
            if any(earlier.iteration == row.iteration for earlier in rows):
                raise UserInputError(f"{where}: iteration {row.iteration} appears twice")
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as error:
        raise UserInputError(f"{path}: not a valid CSV file ({error})") from None
    if not rows:
        raise UserInputError(f"{path}: no iteration rows")
    order = sorted(range(len(rows)), key=lambda i: rows[i].iteration)
    rows, lines = [rows[i] for i in order], [lines[i] for i in order]
    gap = next((i for i, row in enumerate(rows) if row.iteration != i), None)
    if gap is not None:  # the runner writes rows 0, 1, ..., N; row i is iteration i's commit
        listed = ", ".join(str(r.iteration) for r in rows[:6]) + (", ..." if len(rows) > 6
                                                                  else "")
        raise UserInputError(f"{path}: no row for iteration {gap} (rows must be iterations "
                             f"0, 1, ..., N; got {listed})")
    if order != sorted(order):
        first = next(i for i, k in enumerate(order) if k != i)
        raise UserInputError(f"{path} line {lines[first]}: iteration {rows[first].iteration} "
                             "is out of order (the runner writes rows 0, 1, ..., N in order)")
    check_rows(rows, lambda i: f"{path} line {lines[i]}")
    return rows


def _short(text: str, limit: int = 40) -> str:
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}..."


def rows_frame(rows: list[IterationRow]):
    """The rows as a pandas DataFrame, one column per CSV column, NaN where undefined."""
    import pandas as pd

    frame = pd.DataFrame([row.flat() for row in rows], columns=columns())
    numeric = [c for c, (kind, _) in COLUMN_KINDS.items() if kind != "str"]
    frame[numeric] = frame[numeric].apply(pd.to_numeric, errors="coerce")
    return frame


# -------------------------------------------------------------------- summary.json

SHARE = Num(hi=1.0)
CLASS_STATS = Obj({"count": Num("int"), "mean_l2": Num(null=True), "sigma": Num(null=True),
                   "n_within": Num("int"), "weakness": Num()})
"""learning.evaluate.class_statistics of one class (Eq. class_weak)."""
DETECTOR = Obj({name: Num(hi=1.0, null=True)
                for name in ("precision", "recall", "auroc", "flagged_share")})
"""learning.evaluate.detector_metrics (None: undefined)."""
TEST_PARTS = ("l2_steering", "l2_speed", "mean_speed_ms", "mean_abs_speed_error_ms",
              "mean_abs_steering_error_deg")
"""The test-track figures that name the failure (protocol 3 on; absent from older records):
the l2's steering and speed parts, the mean speed and the mean action errors."""
TEST = Obj({"mean_l2": Num(), "unsafe_share": SHARE, "detector": DETECTOR,
            "offroad_per_km": Num(null=True), "mean_abs_lateral_m": Num(), "distance_m": Num(),
            "per_class": Obj({name: CLASS_STATS for name in CLASS_NAMES}),
            **{key: Num() for key in TEST_PARTS}}, optional=TEST_PARTS)
"""What summary.json keeps of each test-track evaluation (learning.evaluate)."""
SELECTION = Obj({"iteration": Num("int"), "test_mean_l2": MapOf(Num()), "test": MapOf(TEST)})
"""One selection rule's pi_i and its test-track evaluations (runs.select)."""
STRESS = Obj({"mean_l2": Num(), "unsafe_share": SHARE, "offroad_events": Num("int"),
              "offroad_per_km": Num(null=True), "mean_abs_lateral_m": Num(),
              "distance_m": Num(), "clean_laps": Num("int"),
              "full_lap_share": Num(hi=1.0, null=True)})
"""What summary.json keeps of each stress-track evaluation (learning.evaluate)."""
STRESS_KEYS = tuple(STRESS.keys)
SUMMARY = Obj({
    "algo": Text(), "seed": Num("int"), "protocol": Text(), "queries_total": Num("int"),
    "queries_per_iteration": ListOf(Num("int")), "budget_spent": Flag(),
    "capped_iterations": ListOf(Num("int", lo=1)), "query_unsafe_share": Num(hi=1.0, null=True),
    "expert_calls_total": Num("int"), "handovers_total": Num("int"),
    "best_iteration": Num("int"), "best_val_mean_l2": Num(null=True),
    "final_eval_mean_l2": Num(null=True), "test_mean_l2": MapOf(Num()), "test": MapOf(TEST),
    "wall_s": Num(), "stress": MapOf(STRESS), "select": Text(), "selections": MapOf(SELECTION),
}, optional=("stress", "select", "selections"))
"""summary.json (:func:`build_summary`): every key, its kind and range; ``stress`` only with
``loop.stress_tracks``; ``select`` and ``selections`` from protocol 3 on (an older record
selected on the validation set, and tested that pi_i alone)."""


def _test_record(tests: dict[str, dict]) -> dict[str, Any]:
    return {t: {k: r[k] for k in TEST.keys if k in r} for t, r in tests.items()}


def build_summary(algo: str, seed: int, protocol: str, rows: list[IterationRow],
                  best: IterationRow, tests: dict[str, dict], wall_s: float,
                  stress: dict[str, dict] | None = None, select: str = "validation",
                  selections: dict[str, tuple[int, dict[str, dict]]] | None = None,
                  ) -> dict[str, Any]:
    """summary.json: the run's totals over rows 1..N, its best iteration (the pi_i that
    ``loop.select`` chose, runs.select) and that learner's test-track evaluations; with
    ``loop.stress_tracks``, also ``stress``: per stress track the closed-loop safety figures
    (:data:`STRESS_KEYS`); ``selections``: per selection rule, (its pi_i, that pi_i's test
    evaluations)."""
    rounds = rows[1:]
    spent = [row.spent for row in rounds]
    queried = sum(row.queries for row in rounds)
    capped = [row.iteration for row in rounds if row.capped]
    truly_unsafe = sum(row.queries - row.queries_true["safe"] for row in rounds)
    summary = {
        "algo": algo,
        "seed": seed,
        "protocol": protocol,
        "queries_total": sum(spent),
        "queries_per_iteration": spent,
        "budget_spent": not capped,
        "capped_iterations": capped,
        "query_unsafe_share": truly_unsafe / queried if queried else None,
        "expert_calls_total": sum(row.expert_calls for row in rounds),
        "handovers_total": sum(row.handovers for row in rounds),
        "best_iteration": best.iteration,
        "best_val_mean_l2": _cell(best.val_mean_l2, "float", 6),
        "final_eval_mean_l2": _cell(rows[-1].eval_mean_l2, "float", 6),
        "test_mean_l2": {t: round(r["mean_l2"], 6) for t, r in tests.items()},
        "test": _test_record(tests),
        "wall_s": round(wall_s, 2),
    }
    if selections is not None:
        summary["select"] = select
        summary["selections"] = {
            rule: {"iteration": iteration,
                   "test_mean_l2": {t: round(r["mean_l2"], 6) for t, r in found.items()},
                   "test": _test_record(found)}
            for rule, (iteration, found) in selections.items()}
    if stress:
        summary["stress"] = {track: {key: result[key] for key in STRESS_KEYS}
                             for track, result in stress.items()}
    return summary


@dataclass(frozen=True)
class RunFacts:
    """What a run's config.yaml says its records must agree with (:func:`run_facts`)."""

    algo: str
    iterations: int
    """loop.iterations: the rows are 0..N."""
    budget: int
    """loop.queries_per_iteration: T, spent by every round that did not end on the step cap."""
    protocol: str
    eval_samples: int
    """eval.samples: the states of every closed-loop evaluation."""
    test_tracks: tuple[str, ...]
    stress_tracks: tuple[str, ...]
    protocol_version: int
    """The protocol version the run was made under (1 where config.yaml has no key)."""
    select: str = "validation"
    """loop.select: the rule that chose best_iteration (validation where config.yaml has no
    key, as every record before protocol 3)."""


FACT_KEYS = {"algo": ("loop", "algo"), "iterations": ("loop", "iterations"),
             "budget": ("loop", "queries_per_iteration"), "protocol": ("loop", "protocol"),
             "eval_samples": ("eval", "samples"), "test_tracks": ("loop", "test_tracks"),
             "stress_tracks": ("loop", "stress_tracks")}
PER_SEED_KEYS = ("seed",)
"""config.yaml keys that legitimately differ between the seeds of one algorithm."""
SAME_CONFIG_IGNORES = (*PER_SEED_KEYS, "protocol_version", *RUN_ONLY_KEYS)
"""What the seeds of one algorithm may differ in: the seed, settings that move no metric, and
the protocol version (compared on its own, across algorithms too)."""


def run_facts(config: dict[str, Any], where: str) -> RunFacts:
    """The :class:`RunFacts` of a config as config.yaml holds it (``Config.to_dict()``)."""
    if not isinstance(config, dict):
        raise UserInputError(f"{where}: not a mapping of config groups")
    found: dict[str, Any] = {}
    for name, (group, key) in FACT_KEYS.items():
        section = config.get(group)
        if isinstance(section, dict) and name == "stress_tracks":
            section = {key: []} | section  # a config.yaml of before the stress suite: none
        if not isinstance(section, dict) or key not in section:
            raise UserInputError(f"{where}: no key {group}.{key}")
        value = section[key]
        if name in ("test_tracks", "stress_tracks"):
            if not isinstance(value, list) or not all(isinstance(t, str) for t in value):
                raise UserInputError(f"{where}: {group}.{key} is not a list of track names: "
                                     f"{_shown(value)}")
            value = tuple(value)
        elif name in ("algo", "protocol"):
            Text().check(value, f"{group}.{key}", where)
        else:
            check_number(value, "int", f"{group}.{key}", where, lo=1 if name ==
                         "eval_samples" else 0)
        found[name] = value
    version = config.get("protocol_version", 1)  # a config.yaml of before the key: version 1
    check_number(version, "int", "protocol_version", where, lo=1)
    loop = config.get("loop")
    select = loop.get("select", "validation") if isinstance(loop, dict) else "validation"
    if select not in SELECTIONS:
        raise UserInputError(f"{where}: loop.select is {_shown(select)}, not one of "
                             f"{', '.join(SELECTIONS)}")
    return RunFacts(**found, protocol_version=version, select=select)


def check_run(rows: list[IterationRow], summary: dict[str, Any], facts: RunFacts,
              algo: str, seed: int, rows_file: str, summary_file: str) -> None:
    """The rules between a run's rows, its summary (both already checked alone) and its
    config (``facts``): one UserInputError line naming the file and the field."""
    last = rows[-1].iteration
    if algo != facts.algo:
        raise UserInputError(f"{summary_file}: the run of {algo} was made with loop.algo "
                             f"{facts.algo!r}")
    if last != facts.iterations:
        raise UserInputError(f"{rows_file}: rows 0..{last}, but loop.iterations is "
                             f"{facts.iterations} (rows 0..{facts.iterations})")
    for row in rows[1:]:
        if row.spent > facts.budget or (row.capped is False and row.spent != facts.budget):
            state = "ended on the step cap" if row.capped else "did not end on the step cap"
            what = (f"column 'queries' is {row.queries}" if not row.detector_labels else
                    f"columns 'queries' and 'detector_labels' sum to {row.spent}")
            raise UserInputError(
                f"{rows_file} row {row.iteration}: {what}, but "
                f"the budget loop.queries_per_iteration is {facts.budget} and the round "
                f"{state} (column 'capped')")
        if row.capped and row.spent == facts.budget:
            raise UserInputError(f"{rows_file} row {row.iteration}: column 'capped' is 1, but "
                                 f"the round spent its whole budget ({facts.budget})")

    def same(key: str, value: Any, expected: Any, why: str) -> None:
        if value != expected:
            raise UserInputError(f"{summary_file}: {key} is {_shown(value)}, but {why} "
                                 f"{_shown(expected)}")

    rounds = rows[1:]
    same("algo", summary["algo"], algo, "its folder is")
    same("seed", summary["seed"], seed, "its folder is seed")
    same("protocol", summary["protocol"], facts.protocol, "config.yaml's loop.protocol is")
    spent = [row.spent for row in rounds]
    same("queries_per_iteration", summary["queries_per_iteration"], spent,
         "iterations.csv's rows 1..N give (queries and detector_labels)")
    same("queries_total", summary["queries_total"], sum(spent),
         "iterations.csv's rows 1..N sum to (queries and detector_labels)")
    if all(row.capped is not None for row in rounds):
        capped = [row.iteration for row in rounds if row.capped]
        same("capped_iterations", summary["capped_iterations"], capped,
             "iterations.csv's column 'capped' gives")
    same("budget_spent", summary["budget_spent"], not summary["capped_iterations"],
         "capped_iterations gives")
    for key, column in (("expert_calls_total", "expert_calls"),
                        ("handovers_total", "handovers")):
        values = [row.value(column) for row in rounds]
        if None not in values:
            same(key, summary[key], sum(values), f"iterations.csv's column {column!r} sums to")
    if all(row.queries_true["safe"] is not None for row in rounds):
        unsafe = sum(row.queries - row.queries_true["safe"] for row in rounds)
        queried = sum(row.queries for row in rounds)
        share = unsafe / queried if queried else None
        recorded = summary["query_unsafe_share"]
        if (share is None) != (recorded is None) or (
                share is not None and not _close(recorded, share, 9)):
            same("query_unsafe_share", recorded, share, "iterations.csv's counts give")
    best = summary["best_iteration"]
    if not 0 <= best <= last:
        raise UserInputError(f"{summary_file}: best_iteration is {best}, but the run has "
                             f"iterations 0..{last} ({rows_file})")
    same("best_val_mean_l2", summary["best_val_mean_l2"], rows[best].val_mean_l2,
         f"iterations.csv's row {best} has val_mean_l2")
    from sdagger_cli.runs.select import RULE_WORDS, check_selections, chosen

    rule = facts.select
    choice = chosen(rows, rule)
    if choice is not None:
        same("best_iteration", best, choice, f"loop.select={rule} ({RULE_WORDS[rule]}) in "
             "iterations.csv is row")
    same("final_eval_mean_l2", summary["final_eval_mean_l2"], rows[-1].eval_mean_l2,
         f"iterations.csv's last row ({last}) has eval_mean_l2")
    tracks = sorted(facts.test_tracks)
    same("test_mean_l2's tracks", sorted(summary["test_mean_l2"]), tracks,
         "config.yaml's loop.test_tracks are")
    same("test's tracks", sorted(summary["test"]), tracks, "config.yaml's loop.test_tracks are")
    same("stress's tracks", sorted(summary.get("stress", {})), sorted(facts.stress_tracks),
         "config.yaml's loop.stress_tracks are")
    for track, result in summary["test"].items():
        same(f"test_mean_l2.{track}", summary["test_mean_l2"][track],
             round(result["mean_l2"], 6), f"test.{track}.mean_l2 rounds to")
        _check_classes(result, facts.eval_samples, f"test.{track}", summary_file)
    check_selections(summary, rows, rule, same)


def _check_classes(result: dict, samples: int, key: str, where: str) -> None:
    """A test evaluation's per-class counts: the maneuver classes partition its
    ``eval.samples`` states, "safe" holds (1 - unsafe_share) of them, each class's n_within
    at most its count, and a class without states has no mean."""
    per_class = result["per_class"]
    total = sum(per_class[name]["count"] for name in UNSAFE_CLASS_NAMES)
    if total != samples:
        raise UserInputError(f"{where}: {key}.per_class counts of {', '.join(UNSAFE_CLASS_NAMES)}"
                             f" sum to {total}, but config.yaml's eval.samples is {samples}")
    safe = per_class["safe"]["count"]
    if abs(safe - (1 - result["unsafe_share"]) * samples) > 0.5:
        raise UserInputError(f"{where}: {key}.per_class.safe.count is {safe}, but "
                             f"unsafe_share {result['unsafe_share']} of {samples} states "
                             f"leaves {round((1 - result['unsafe_share']) * samples)} safe")
    for name, stats in per_class.items():
        at = f"{key}.per_class.{name}"
        if stats["n_within"] > stats["count"]:
            raise UserInputError(f"{where}: {at}.n_within is {stats['n_within']}, more than "
                                 f"its count {stats['count']}")
        if (stats["count"] == 0) != (stats["mean_l2"] is None):
            raise UserInputError(f"{where}: {at}.mean_l2 is {_shown(stats['mean_l2'])} with "
                                 f"count {stats['count']} (null exactly when count is 0)")


def check_summary(summary: Any, where: str) -> None:
    """summary.json alone against :data:`SUMMARY`."""
    SUMMARY.check(summary, "", where)


def write_summary(path: Path, summary: dict[str, Any], rows: list[IterationRow],
                  facts: RunFacts, algo: str, seed: int) -> None:
    """summary.json, atomically, after the same checks the reader makes (never written when
    they fail: :class:`RecordInvalid`)."""
    try:
        check_summary(json.loads(json.dumps(summary)), str(path))
        check_run(rows, summary, facts, algo, seed, "iterations.csv", str(path))
    except UserInputError as error:
        raise RecordInvalid(str(error)) from None
    atomic_write_json(path, summary)


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [key for key, _ in pairs]
    twice = next((key for i, key in enumerate(keys) if key in keys[:i]), None)
    if twice is not None:
        raise _Duplicate(twice)
    return dict(pairs)


class _Duplicate(Exception):
    pass


def load_summary(path: Path) -> dict[str, Any]:
    """A summary.json as written, checked against :data:`SUMMARY` (NaN and Infinity, which
    JSON does not have, are refused by name; so is a key given twice)."""
    path = Path(path)
    text = _read_record(path, "a text JSON file")
    try:
        payload = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as error:
        raise UserInputError(
            f"{path}: not valid JSON ({error.msg}, line {error.lineno})"
        ) from None
    except _Duplicate as error:
        raise UserInputError(f"{path}: key {_short(str(error))} appears twice in one "
                             "object") from None
    except RecursionError:
        raise UserInputError(f"{path}: not a summary.json (JSON nested too deeply)") from None
    except ValueError as error:  # an integer of thousands of digits
        raise UserInputError(f"{path}: not valid JSON ({str(error)[:80]})") from None
    if not isinstance(payload, dict):
        raise UserInputError(
            f"{path}: expected a JSON object, got a JSON {_json_kind(payload)}"
        )
    check_summary(payload, str(path))
    return payload


def report_view(summary: dict[str, Any]) -> dict[str, Any]:
    """A checked summary as the report uses it: its counts and test l2 as floats."""
    view = dict(summary)
    for key in ("queries_total", "best_iteration", "wall_s"):
        view[key] = float(summary[key])
    view["test_mean_l2"] = {str(t): float(v) for t, v in summary["test_mean_l2"].items()}
    return view


def read_summary(path: Path) -> dict[str, Any]:
    """A summary.json (:func:`load_summary`), as the report uses it (:func:`report_view`)."""
    return report_view(load_summary(path))


def _json_kind(value: Any) -> str:
    return {list: "array", dict: "object", str: "string", bool: "boolean",
            type(None): "null"}.get(type(value), "number")


def summary_metrics(summary: dict) -> dict:
    """summary.json without its timing: what must match between a resumed and a clean run."""
    return {k: v for k, v in summary.items() if k != "wall_s"}


# --------------------------------------------------------------------- config.yaml

MAX_CONFIG_BYTES = 1 << 20


def read_run_config(path: Path) -> dict[str, Any]:
    """A run's config.yaml (config.load.save_config) as a mapping; one line when it is not."""
    import yaml

    path = Path(path)
    text = _read_record(path, "a YAML config file")
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        if any(isinstance(event, yaml.AliasEvent) for event in yaml.parse(text, Loader=loader)):
            raise UserInputError(f"{path}: not a config.yaml (it uses YAML aliases, which "
                                 "save_config never writes)")
        config = yaml.load(text, Loader=loader)  # noqa: S506 (a safe loader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserInputError(f"{path}: not valid YAML{line}") from None
    except RecursionError:
        raise UserInputError(f"{path}: not a config.yaml (nested too deeply)") from None
    if not isinstance(config, dict):
        raise UserInputError(f"{path}: not a config.yaml (not a mapping of config groups)")
    return config
