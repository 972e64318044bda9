"""What each gate did, from its runs' per-iteration records: :func:`gates_table`, the
take-overs by rule, hand-backs, thresholds and an algorithm's own logged plan (runs.records'
``takeovers_<rule>`` and ``plan_<key>`` columns)."""

from __future__ import annotations

import pandas as pd

from sdagger_cli.report.fmt import fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import mean
from sdagger_cli.report.table import Table, frame

GATE_COLUMNS = ("takeovers_novelty", "takeovers_risk", "takeovers_margin", "takeovers_heading",
                "takeovers_classifier", "handbacks", "handback_threshold", "risk_threshold",
                "risk_failures")
"""The fixed record columns of a gate's doing (docs/protocol.md)."""
GATE_PREFIXES = ("takeovers_", "plan_")
"""An algorithm's own columns (runs.records: its rules' take-overs, its Plan.log keys)."""


def gate_columns(run: Run) -> list[str]:
    """The gate's numeric columns with a value in one of the run's rounds (rows 1..N)."""
    rounds = run.frame.loc[run.frame.index >= 1]
    return [c for c in run.frame.columns
            if (c in GATE_COLUMNS or c.startswith(GATE_PREFIXES))
            and pd.api.types.is_numeric_dtype(rounds[c]) and rounds[c].notna().any()]


def has_gates(runs: dict[str, list[Run]]) -> bool:
    """Whether any run records what a gate did (:func:`gate_columns`)."""
    return any(gate_columns(run) for algo_runs in runs.values() for run in algo_runs)


def gates_table(runs: dict[str, list[Run]]) -> Table:
    """Per algorithm and gate column: its mean per round (rounds 1..N, then over the seeds),
    its first and last round's values (mean over the seeds), and the seeds."""
    header = ["Algorithm", "record column", "per round", "round 1", "round N", "seeds"]
    csv_header = ["algo", "column", "per_round", "first_round", "last_round", "n"]
    shown, data, rules = [], [], set()
    for algo, algo_runs in runs.items():
        names = list(dict.fromkeys(c for run in algo_runs for c in gate_columns(run)))
        if names and shown:
            rules.add(len(shown))
        for position, column in enumerate(names):
            having = [run for run in algo_runs if column in gate_columns(run)]
            per_round = mean([float(run.frame.loc[run.frame.index >= 1, column].mean())
                              for run in having])
            first = mean([run.value(1, column) for run in having])
            last = mean([run.value(max(run.iterations), column) for run in having])
            cells = [fmt_float(v, 3) for v in (per_round, first, last)]
            shown.append([display_name(algo) if position == 0 else "", f"`{column}`", *cells,
                          str(len(having))])
            data.append([algo, column, *cells, str(len(having))])
    notes = ["What each gate did, from its runs' per-iteration records: take-overs by rule "
             "(takeovers_<rule>, each rule an algorithm declares), hand-backs, its thresholds, "
             "and any key of its logged plan (plan_<key>). per round: the mean over rounds "
             "1..N, then over the seeds; round 1 and round N: those rounds' values, mean over "
             "the seeds; seeds: the runs with the column."]
    return Table("gates_table", "What each gate did, per round", notes, frame(header, shown),
                 frame(csv_header, data), rules=rules)
