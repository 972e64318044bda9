"""Which pi_i a run returns (``loop.select``): a choice among the checkpoints a run has made.

Algorithm 1 returns "the best pi_i over the validation set". With the paper's clean D0 that set
is 1000 expert states, where a policy that copies its last speed command is exactly right, so it
cannot see what interaction repairs (docs/archive/protocol-3.md). The rules:

- ``validation``: the lowest val_mean_l2 (the paper's; protocol 2 and before, the only rule);
- ``closed_loop``: the lowest eval_mean_l2, pi_i driving alone on the *train* track from its own
  seed stream ``("eval", i)`` (never a test track);
- ``last``: pi_N.

Ties go to the earliest iteration. Every run tests the pi_i of each rule on the test tracks
(the same streams for each, so they differ by the policy alone) and keeps them all in
summary.json's ``selections``; ``loop.select`` names the one that is ``best_iteration`` and
``test``, so that a study of the rule costs no rerun.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

RULE_WORDS = {"validation": "the lowest val_mean_l2",
              "closed_loop": "the lowest eval_mean_l2 (the train track)",
              "last": "the last iteration"}
"""Each ``loop.select`` rule in words (config.schema.SELECTIONS), for error lines."""
_COLUMN = {"validation": "val_mean_l2", "closed_loop": "eval_mean_l2"}


def chosen(rows: list, rule: str) -> int | None:
    """The iteration ``rule`` picks among ``rows`` (IterationRow); None where a row lacks the
    column the rule reads (a record that cannot say)."""
    if rule == "last":
        return rows[-1].iteration
    column = _COLUMN[rule]
    if any(getattr(row, column) is None for row in rows):
        return None
    return min(rows, key=lambda row: (getattr(row, column), row.iteration)).iteration


def choices(rows: list) -> dict[str, int]:
    """Every rule's iteration, in RULE_WORDS's order (a run's rows have every column)."""
    return {rule: chosen(rows, rule) for rule in RULE_WORDS}


def check_selections(summary: dict[str, Any], rows: list, rule: str,
                     same: Callable[[str, Any, Any, str], None]) -> None:
    """summary.json's ``select`` and ``selections`` agree with its rows and its headline: each
    rule's iteration is the one its rows give, ``select`` is config.yaml's, and the selected
    rule's tests are ``test`` (``same(key, value, expected, why)`` raises on a difference)."""
    if "selections" not in summary:
        return
    same("select", summary.get("select"), rule, "config.yaml's loop.select is")
    same("selections' rules", sorted(summary["selections"]), sorted(RULE_WORDS),
         "every run records each of")
    for name, entry in summary["selections"].items():
        expected = chosen(rows, name)
        if expected is not None:
            same(f"selections.{name}.iteration", entry["iteration"], expected,
                 f"{RULE_WORDS[name]} in iterations.csv is row")
        same(f"selections.{name}.test's tracks", sorted(entry["test"]),
             sorted(summary["test"]), "test holds")
        for track, result in entry["test"].items():
            same(f"selections.{name}.test_mean_l2.{track}", entry["test_mean_l2"].get(track),
                 round(result["mean_l2"], 6), f"selections.{name}.test.{track}.mean_l2 rounds to")
    headline = summary["selections"][rule]["test"]
    for track, result in summary["test"].items():
        for key in sorted(result.keys() | headline[track].keys()):
            same(f"selections.{rule}.test.{track}.{key}", headline[track].get(key),
                 result.get(key), f"loop.select is {rule}, so it is test.{track}.{key}:")
