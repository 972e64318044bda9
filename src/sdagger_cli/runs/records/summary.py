"""summary.json and config.yaml (runs.records): the summary's schema (:class:`Summary`, a
strict pydantic model: :mod:`.checks`), its building from the rows, and the bounded reads of
both files. The rules between a run's files are :mod:`.run`'s."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError, create_model

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json
from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.learning.figures import ClosedLoopEvaluation
from sdagger_cli.runs.records.checks import (
    COUNT,
    FLAG,
    NAME,
    SHARE,
    STRICT,
    RecordInvalid,
    _read_record,
    json_kind,
    number,
    one_line,
    short,
)
from sdagger_cli.runs.records.rows import IterationRow
from sdagger_cli.runs.records.run import (
    TOTAL_KEYS,
    RunFacts,
    check_run,
    iterate_figures,
    round_totals,
)

NUMBER = number()
"""A finite number >= 0."""
MAYBE = number(null=True)
"""The same, or null (undefined)."""
MAYBE_SHARE = number(hi=1.0, null=True)
ROUND = number("int", lo=1)
"""An aggregation round's number, 1..N."""


class ClassStats(BaseModel):
    """learning.evaluate.class_statistics of one class (Eq. class_weak)."""

    model_config = STRICT
    count: COUNT
    mean_l2: MAYBE
    sigma: MAYBE
    n_within: COUNT
    weakness: NUMBER


class Detector(BaseModel):
    """learning.evaluate.detector_metrics (None: undefined)."""

    model_config = STRICT
    precision: MAYBE_SHARE
    recall: MAYBE_SHARE
    auroc: MAYBE_SHARE
    flagged_share: MAYBE_SHARE


PerClass = create_model("PerClass", __config__=STRICT,
                        **{name: (ClassStats, ...) for name in CLASS_NAMES})
"""One :class:`ClassStats` per class (labels.CLASS_NAMES)."""


class Evaluation(BaseModel):
    """What summary.json keeps of each test-track evaluation (learning.evaluate). The parts
    that name the failure (:data:`TEST_PARTS`) are protocol 3's on, absent from older
    records."""

    model_config = STRICT
    mean_l2: NUMBER
    unsafe_share: SHARE
    detector: Detector
    offroad_per_km: MAYBE
    mean_abs_lateral_m: NUMBER
    distance_m: NUMBER
    per_class: PerClass
    l2_steering: NUMBER = None
    """The l2's steering part (labels.scaled_parts)."""
    l2_speed: NUMBER = None
    mean_speed_ms: NUMBER = None
    mean_abs_speed_error_ms: NUMBER = None
    mean_abs_steering_error_deg: NUMBER = None


TEST_PARTS = ("l2_steering", "l2_speed", "mean_speed_ms", "mean_abs_speed_error_ms",
              "mean_abs_steering_error_deg")
"""The test-track figures that name the failure: the l2's steering and speed parts, the mean
speed and the mean action errors (:class:`Evaluation`'s optional keys)."""
TEST_KEYS = tuple(Evaluation.model_fields)


class Selection(BaseModel):
    """One selection rule's pi_i and its test-track evaluations (runs.select)."""

    model_config = STRICT
    iteration: COUNT
    test_mean_l2: dict[NAME, NUMBER]
    test: dict[NAME, Evaluation]


class Stress(BaseModel):
    """What summary.json keeps of each stress-track evaluation (learning.evaluate)."""

    model_config = STRICT
    mean_l2: NUMBER
    unsafe_share: SHARE
    offroad_events: COUNT
    offroad_per_km: MAYBE
    mean_abs_lateral_m: NUMBER
    distance_m: NUMBER
    clean_laps: COUNT
    full_lap_share: MAYBE_SHARE


STRESS_KEYS = tuple(Stress.model_fields)


class Summary(BaseModel):
    """summary.json (:func:`build_summary`): every key, its kind and range; ``stress`` only
    with ``loop.stress_tracks``; ``select`` and ``selections`` from protocol 3 on (an older
    record selected on the validation set, and tested that pi_i alone)."""

    model_config = STRICT
    algo: NAME
    seed: COUNT
    protocol: NAME
    queries_total: COUNT
    queries_per_iteration: list[COUNT]
    budget_spent: FLAG
    capped_iterations: list[ROUND]
    query_unsafe_share: MAYBE_SHARE
    expert_calls_total: COUNT
    handovers_total: COUNT
    best_iteration: COUNT
    best_val_mean_l2: MAYBE
    final_eval_mean_l2: MAYBE
    test_mean_l2: dict[NAME, NUMBER]
    test: dict[NAME, Evaluation]
    wall_s: NUMBER
    stress: dict[NAME, Stress] = None
    select: NAME = None
    selections: dict[NAME, Selection] = None


def _test_record(tests: dict[str, ClosedLoopEvaluation]) -> dict[str, Any]:
    """What summary.json keeps of each test-track evaluation (:class:`Evaluation`); a part
    of :data:`TEST_PARTS` that an evaluation does not hold (None) is left out, as in a record
    of before them."""
    return {t: {k: v for k, v in r.to_dict().items()
                if k in TEST_KEYS and not (k in TEST_PARTS and v is None)}
            for t, r in tests.items()}


def build_summary(algo: str, seed: int, protocol: str, rows: list[IterationRow],
                  best: IterationRow, tests: dict[str, ClosedLoopEvaluation], wall_s: float,
                  stress: dict[str, ClosedLoopEvaluation] | None = None,
                  select: str = "validation",
                  selections: dict[str, tuple[int, dict[str, ClosedLoopEvaluation]]] | None = None,
                  ) -> dict[str, Any]:
    """summary.json: the run's totals over rows 1..N, its best iteration (the pi_i that
    ``loop.select`` chose, runs.select) and that learner's test-track evaluations; with
    ``loop.stress_tracks``, also ``stress``: per stress track the closed-loop safety figures
    (:data:`STRESS_KEYS`); ``selections``: per selection rule, (its pi_i, that pi_i's test
    evaluations)."""
    totals = round_totals(rows)
    summary = {
        "algo": algo,
        "seed": seed,
        "protocol": protocol,
        **{key: totals[key] for key in TOTAL_KEYS},
        "best_iteration": best.iteration,
        **iterate_figures(rows, best),
        "test_mean_l2": {t: round(r.mean_l2, 6) for t, r in tests.items()},
        "test": _test_record(tests),
        "wall_s": round(wall_s, 2),
    }
    if selections is not None:
        summary["select"] = select
        summary["selections"] = {
            rule: {"iteration": iteration,
                   "test_mean_l2": {t: round(r.mean_l2, 6) for t, r in found.items()},
                   "test": _test_record(found)}
            for rule, (iteration, found) in selections.items()}
    if stress:
        summary["stress"] = {track: {key: getattr(result, key) for key in STRESS_KEYS}
                             for track, result in stress.items()}
    return summary


def check_summary(summary: Any, where: str) -> None:
    """summary.json alone against :class:`Summary`: its first mistake as one line."""
    try:
        Summary.model_validate(summary)
    except ValidationError as error:
        raise one_line(error, where) from None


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
    """A summary.json as written, checked against :class:`Summary` (NaN and Infinity, which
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
        raise UserInputError(f"{path}: key {short(str(error))} appears twice in one "
                             "object") from None
    except RecursionError:
        raise UserInputError(f"{path}: not a summary.json (JSON nested too deeply)") from None
    except ValueError as error:  # an integer of thousands of digits
        raise UserInputError(f"{path}: not valid JSON ({str(error)[:80]})") from None
    if not isinstance(payload, dict):
        raise UserInputError(
            f"{path}: expected a JSON object, got a JSON {json_kind(payload)}"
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
