"""summary.json and config.yaml (runs.records): the summary's schema (:data:`SUMMARY`), its
building from the rows, the rules between a run's rows, summary and config
(:func:`check_run`), and the bounded reads of both files."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdagger_cli.config.schema import RUN_ONLY_KEYS, SELECTIONS
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json
from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES
from sdagger_cli.runs.records.checks import (
    Flag,
    ListOf,
    MapOf,
    Num,
    Obj,
    RecordInvalid,
    Text,
    _json_kind,
    _read_record,
    _short,
    _shown,
    check_number,
)
from sdagger_cli.runs.records.rows import IterationRow, _cell, _close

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
