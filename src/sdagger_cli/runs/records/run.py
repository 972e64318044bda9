"""The rules between one run's files (runs.records): what its config.yaml says
(:class:`RunFacts`), and the consistency of its iterations.csv rows, its summary.json and that
config (:func:`check_run`), each violation one UserInputError line naming the file and the
field. Each file alone is checked by its own module (:mod:`.rows`, :mod:`.summary`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sdagger_cli.config.schema import RUN_ONLY_KEYS, SELECTIONS
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import UNSAFE_CLASS_NAMES
from sdagger_cli.runs.records.checks import NAME, check, number, shown
from sdagger_cli.runs.records.row_rules import _close
from sdagger_cli.runs.records.rows import IterationRow, _cell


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
                                     f"{shown(value)}")
            value = tuple(value)
        elif name in ("algo", "protocol"):
            check(NAME, value, f"{group}.{key}", where)
        else:
            check(number("int", lo=1 if name == "eval_samples" else 0), value, f"{group}.{key}",
                  where)
        found[name] = value
    version = config.get("protocol_version", 1)  # a config.yaml of before the key: version 1
    check(number("int", lo=1), version, "protocol_version", where)
    loop = config.get("loop")
    select = loop.get("select", "validation") if isinstance(loop, dict) else "validation"
    if select not in SELECTIONS:
        raise UserInputError(f"{where}: loop.select is {shown(select)}, not one of "
                             f"{', '.join(SELECTIONS)}")
    return RunFacts(**found, protocol_version=version, select=select)


TOTAL_KEYS = ("queries_total", "queries_per_iteration", "budget_spent", "capped_iterations",
              "query_unsafe_share", "expert_calls_total", "handovers_total")
"""summary.json's keys that :func:`round_totals` derives from rows 1..N."""


def round_totals(rows: list[IterationRow]) -> dict[str, Any]:
    """summary.json's totals over the rounds (rows 1..N), the one derivation of them: labels
    spent per round and in all (queries and detector_labels), the rounds that ended on the
    step cap, the share of queried states truly unsafe (None when none was queried), expert
    calls and hand-overs. A total whose column an older record's rows lack is left out: it
    cannot be derived, and the reader keeps the recorded value (:func:`check_run`)."""
    rounds = rows[1:]
    spent = [row.spent for row in rounds]
    totals: dict[str, Any] = {"queries_total": sum(spent), "queries_per_iteration": spent}
    if all(row.capped is not None for row in rounds):
        capped = [row.iteration for row in rounds if row.capped]
        totals |= {"budget_spent": not capped, "capped_iterations": capped}
    if all(row.queries_true["safe"] is not None for row in rounds):
        queried = sum(row.queries for row in rounds)
        unsafe = sum(row.queries - row.queries_true["safe"] for row in rounds)
        totals["query_unsafe_share"] = unsafe / queried if queried else None
    for key, column in (("expert_calls_total", "expert_calls"),
                        ("handovers_total", "handovers")):
        values = [row.value(column) for row in rounds]
        if None not in values:
            totals[key] = sum(values)
    return totals


def iterate_figures(rows: list[IterationRow], best: IterationRow) -> dict[str, Any]:
    """summary.json's figures of two rows: the chosen pi_i's validation l2 and the last
    iterate's closed-loop l2, as their rows round them."""
    return {"best_val_mean_l2": _cell(best.val_mean_l2, "float", 6),
            "final_eval_mean_l2": _cell(rows[-1].eval_mean_l2, "float", 6)}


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
            raise UserInputError(f"{summary_file}: {key} is {shown(value)}, but {why} "
                                 f"{shown(expected)}")

    same("algo", summary["algo"], algo, "its folder is")
    same("seed", summary["seed"], seed, "its folder is seed")
    same("protocol", summary["protocol"], facts.protocol, "config.yaml's loop.protocol is")
    totals = round_totals(rows)
    totals.setdefault("budget_spent", not summary["capped_iterations"])
    for key, derived in totals.items():
        recorded = summary[key]
        alike = (_close(recorded, derived, 9)
                 if key == "query_unsafe_share" and None not in (recorded, derived)
                 else recorded == derived)
        if not alike:
            same(key, recorded, derived, "iterations.csv's rows 1..N give")
    best = summary["best_iteration"]
    if not 0 <= best <= last:
        raise UserInputError(f"{summary_file}: best_iteration is {best}, but the run has "
                             f"iterations 0..{last} ({rows_file})")
    figures = iterate_figures(rows, rows[best])
    same("best_val_mean_l2", summary["best_val_mean_l2"], figures["best_val_mean_l2"],
         f"iterations.csv's row {best} has val_mean_l2")
    from sdagger_cli.runs.select import RULE_WORDS, check_selections, chosen

    rule = facts.select
    choice = chosen(rows, rule)
    if choice is not None:
        same("best_iteration", best, choice, f"loop.select={rule} ({RULE_WORDS[rule]}) in "
             "iterations.csv is row")
    same("final_eval_mean_l2", summary["final_eval_mean_l2"], figures["final_eval_mean_l2"],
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
            raise UserInputError(f"{where}: {at}.mean_l2 is {shown(stats['mean_l2'])} with "
                                 f"count {stats['count']} (null exactly when count is 0)")
