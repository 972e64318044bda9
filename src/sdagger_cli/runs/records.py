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
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json, atomic_write_text, read_bounded
from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES

REQUIRED_COLUMNS = ("iteration", "queries")
"""What a file must hold to be read at all; any other column may be absent (None)."""
MAX_RECORD_BYTES = 16 << 20
"""An iterations.csv or summary.json is a few KiB; one over 16 MiB is refused unread."""


def _read_record(path: Path, what: str) -> str:
    """A record file's text: refused in one line when it is not a file, too big (checked
    before reading) or not UTF-8 text."""
    data = read_bounded(path, MAX_RECORD_BYTES, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise UserInputError(f"{path}: not {what} (not UTF-8 text)") from None


def _value(kind: str, digits: int | None = None, default: Any = None):
    """A column of ``kind`` (int, float, bool or str), rounded to ``digits`` on writing."""
    return field(default=default, metadata={"kind": kind, "digits": digits})


def _per_class(prefix: str, classes: tuple[str, ...], kind: str, digits: int | None = None):
    """One column per class, ``<prefix><class>``."""
    return field(default_factory=dict, metadata={"prefix": prefix, "classes": classes,
                                                 "kind": kind, "digits": digits})


@dataclass
class IterationRow:
    """One iterations.csv row (module docstring). None: undefined, or absent from the file."""

    iteration: int = field(metadata={"kind": "int", "digits": None})
    """0: the initial learner; i >= 1: aggregation round i and the pi_i trained after it."""
    queries: int = _value("int", default=0)
    """Expert labels added to the dataset this round (the budget T, unless capped)."""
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
    eval_offroad_per_km: float | None = _value("float", 4)
    eval_mean_abs_lateral_m: float | None = _value("float", 4)
    eval_distance_m: float | None = _value("float", 2)
    val_unsafe_share: float | None = _value("float", 6)
    """Share of validation samples with l2 > tau_safe."""
    eval_unsafe_share: float | None = _value("float", 6)
    """Share of the states pi_i drives to alone with l2 > tau_safe."""
    detector_precision: float | None = _value("float", 6)
    """The class head as an unsafe detector on pi_i's own drive (evaluate.detector_metrics)."""
    detector_recall: float | None = _value("float", 6)
    detector_auroc: float | None = _value("float", 6)
    expert_calls: int | None = _value("int", default=0)
    """Expert actions computed to decide only (not labelled, not executed)."""
    handovers: int | None = _value("int", default=0)
    """Changes of driver between consecutive steps of one car."""
    rollout_steps: int | None = _value("int", default=0)
    """Car-steps driven this round to spend the budget."""
    rollout_offroad_events: int | None = _value("int", default=0)
    capped: bool | None = _value("bool", default=False)
    """The round ended on ``loop.max_rollout_steps`` with queries unspent."""
    query_unsafe_share: float | None = _value("float", 6)
    """Share of this round's queried states that were truly unsafe."""
    steps_per_query: float | None = _value("float", 3)
    dataset_size: int | None = _value("int", default=0)
    """|D_i|, samples (every camera) after this round."""
    wall_s: float | None = _value("float", 2)
    dominant: str | None = _value("str", default="")
    """Selective: the dominant classes of this round, ';'-joined."""
    allowable: str | None = _value("str", default="")
    """Selective: the allowable classes of this round, ';'-joined."""
    beta: float | None = _value("float", 6)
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
    handbacks: int | None = _value("int")
    """Gated algorithms: steps at which the expert handed the car back this round."""

    # ---------------------------------------------------------------- building

    @classmethod
    def build(cls, iteration: int, stats, info: dict, validation: dict, evaluation: dict,
              dataset_size: int, wall_s: float) -> IterationRow:
        """A row from aggregation round ``iteration``'s ``stats`` (algorithms.rollout.CollectStats;
        None for row 0), ``info`` (the log of the algorithm's iteration plan), pi_i's
        validation report and closed-loop evaluation (learning.evaluate)."""
        per_class, detector = validation["per_class"], evaluation["detector"]
        row = cls(
            iteration=iteration,
            weakness={name: per_class[name]["weakness"] for name in UNSAFE_CLASS_NAMES},
            val_l2={name: per_class[name]["mean_l2"] for name in CLASS_NAMES},
            val_mean_l2=validation["mean_l2"],
            eval_mean_l2=evaluation["mean_l2"],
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
        row.queries_by_class = dict(zip(CLASS_NAMES, stats.queries_by_class, strict=True))
        row.queries_true = dict(zip(CLASS_NAMES, stats.true_classes, strict=True))
        row.expert_calls = stats.expert_calls
        row.handovers = stats.handovers
        row.rollout_steps = stats.steps
        row.rollout_offroad_events = stats.offroad_events
        row.capped = stats.capped
        row.query_unsafe_share = stats.query_unsafe_share
        row.steps_per_query = stats.steps_per_query
        rules = stats.takeovers_by_rule
        row.takeovers_novelty, row.takeovers_risk = rules.get("novelty"), rules.get("risk")
        row.takeovers_margin, row.takeovers_heading = rules.get("margin"), rules.get("heading")
        row.handbacks = stats.handbacks
        return row.rounded()

    def rounded(self) -> IterationRow:
        """The row as the CSV holds it: numbers rounded to their columns' digits, so a row
        built in memory equals the one read back on resume."""
        flat = {}
        for column, value in self.flat().items():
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


def columns() -> list[str]:
    """iterations.csv's header, in order."""
    return list(IterationRow(iteration=0).flat())


def _kinds() -> dict[str, tuple[str, int | None]]:
    """Column -> (kind, digits): kind is int, float, bool or str."""
    kinds = {}
    for f in fields(IterationRow):
        kind, digits = f.metadata["kind"], f.metadata["digits"]
        if "prefix" in f.metadata:
            for name in f.metadata["classes"]:
                kinds[f.metadata["prefix"] + name] = (kind, digits)
        else:
            kinds[f.name] = (kind, digits)
    return kinds


COLUMN_KINDS = _kinds()


def _cell(value: Any, kind: str, digits: int | None) -> Any:
    if value is None:
        return ""
    if kind == "bool":
        return int(bool(value))
    if kind == "float" and digits is not None:
        return round(float(value), digits)
    return value


def write_iterations(path: Path, rows: list[IterationRow]) -> None:
    """iterations.csv, atomically: the header of :func:`columns`, one line per row."""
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
    if math.isnan(value) and column not in REQUIRED_COLUMNS:
        return None  # undefined, as an empty cell
    if not math.isfinite(value):
        raise UserInputError(f"{where}: column {column!r} is not a finite number: {text!r}")
    if kind in ("int", "bool"):
        if not (math.isfinite(value) and value == int(value)):
            raise UserInputError(f"{where}: column {column!r} is not an integer: {text!r}")
        return bool(value) if kind == "bool" else int(value)
    return value


def read_iterations(path: Path) -> list[IterationRow]:
    """The rows of an iterations.csv, by iteration; each mistake is one UserInputError line
    naming the file, the line and the column. Unknown columns are ignored."""
    path = Path(path)
    text = _read_record(path, "a text CSV file")
    rows: dict[int, IterationRow] = {}
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if not reader.fieldnames:
            raise UserInputError(f"{path}: empty CSV, expected a header row")
        header = [name.strip() for name in reader.fieldnames]
        reader.fieldnames = header
        absent = [name for name in REQUIRED_COLUMNS if name not in header]
        if absent:
            raise UserInputError(f"{path}: no column {', '.join(absent)} in the header")
        known = [name for name in header if name in COLUMN_KINDS]
        for record in reader:
            where = f"{path} line {reader.line_num}"
            if None in record or any(value is None for value in record.values()):
                raise UserInputError(f"{where}: wrong number of fields")
            row = IterationRow.from_flat({c: _parse(record[c], c, where) for c in known})
            if row.iteration < 0:
                raise UserInputError(f"{where}: negative iteration {row.iteration}")
            if row.iteration in rows:
                raise UserInputError(f"{where}: iteration {row.iteration} appears twice")
            rows[row.iteration] = row
    except csv.Error as error:
        raise UserInputError(f"{path}: not a valid CSV file ({error})") from None
    if not rows:
        raise UserInputError(f"{path}: no iteration rows")
    gap = next((i for i in range(len(rows)) if i not in rows), None)
    if gap is not None:  # the runner writes rows 0, 1, ..., N; row i is iteration i's commit
        listed = ", ".join(str(i) for i in sorted(rows)[:6]) + (", ..." if len(rows) > 6 else "")
        raise UserInputError(f"{path}: no row for iteration {gap} (rows must be iterations "
                             f"0, 1, ..., N; got {listed})")
    return [rows[i] for i in sorted(rows)]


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


def build_summary(algo: str, seed: int, protocol: str, rows: list[IterationRow],
                  best: IterationRow, tests: dict[str, dict], wall_s: float,
                  stress: dict[str, dict] | None = None) -> dict[str, Any]:
    """summary.json: the run's totals over rows 1..N, its best iteration (lowest
    val_mean_l2) and that learner's test-track evaluations; with ``loop.stress_tracks``, also
    ``stress``: per stress track the closed-loop safety figures (:data:`STRESS_KEYS`)."""
    rounds = rows[1:]
    queries = [row.queries for row in rounds]
    capped = [row.iteration for row in rounds if row.capped]
    truly_unsafe = sum(row.queries - row.queries_true["safe"] for row in rounds)
    summary = {
        "algo": algo,
        "seed": seed,
        "protocol": protocol,
        "queries_total": sum(queries),
        "queries_per_iteration": queries,
        "budget_spent": not capped,
        "capped_iterations": capped,
        "query_unsafe_share": truly_unsafe / sum(queries) if sum(queries) else None,
        "expert_calls_total": sum(row.expert_calls for row in rounds),
        "handovers_total": sum(row.handovers for row in rounds),
        "best_iteration": best.iteration,
        "best_val_mean_l2": _cell(best.val_mean_l2, "float", 6),
        "final_eval_mean_l2": _cell(rows[-1].eval_mean_l2, "float", 6),
        "test_mean_l2": {t: round(r["mean_l2"], 6) for t, r in tests.items()},
        "test": {t: {k: r[k] for k in ("mean_l2", "unsafe_share", "detector", "offroad_per_km",
                                       "mean_abs_lateral_m", "distance_m", "per_class")}
                 for t, r in tests.items()},
        "wall_s": round(wall_s, 2),
    }
    if stress:
        summary["stress"] = {track: {key: result[key] for key in STRESS_KEYS}
                             for track, result in stress.items()}
    return summary


STRESS_KEYS = ("mean_l2", "unsafe_share", "offroad_events", "offroad_per_km",
               "mean_abs_lateral_m", "distance_m", "clean_laps", "full_lap_share")
"""What summary.json keeps of each stress-track evaluation (learning.evaluate)."""


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    atomic_write_json(path, summary)


def read_summary(path: Path) -> dict[str, Any]:
    """A summary.json; the keys the report uses are checked for type (one line each)."""
    path = Path(path)
    text = _read_record(path, "a text JSON file")
    try:
        payload = json.loads(text)
    except json.JSONDecodeError as error:
        raise UserInputError(
            f"{path}: not valid JSON ({error.msg} at line {error.lineno})"
        ) from None
    except RecursionError:
        raise UserInputError(f"{path}: not a summary.json (JSON nested too deeply)") from None
    if not isinstance(payload, dict):
        raise UserInputError(
            f"{path}: expected a JSON object, got a JSON {_json_kind(payload)}"
        )

    def number(value: Any, key: str) -> float:
        if value is None:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserInputError(f"{path}: {key} is not a number: {value!r}")
        return float(value)

    summary = dict(payload)
    for key in ("queries_total", "best_iteration", "wall_s"):
        summary[key] = number(payload.get(key), key)
    tracks = payload.get("test_mean_l2") or {}
    if not isinstance(tracks, dict):
        raise UserInputError(f"{path}: test_mean_l2 is not an object of track -> number")
    summary["test_mean_l2"] = {
        str(track): number(value, f"test_mean_l2.{track}") for track, value in tracks.items()
    }
    stress = payload.get("stress") or {}
    if not isinstance(stress, dict) or not all(isinstance(v, dict) for v in stress.values()):
        raise UserInputError(f"{path}: stress is not an object of track -> figures")
    for track, figures in stress.items():
        for key, value in figures.items():
            if value is not None:
                number(value, f"stress.{track}.{key}")
    return summary


def _json_kind(value: Any) -> str:
    return {list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), "number")


def summary_metrics(summary: dict) -> dict:
    """summary.json without its timing: what must match between a resumed and a clean run."""
    return {k: v for k, v in summary.items() if k != "wall_s"}
