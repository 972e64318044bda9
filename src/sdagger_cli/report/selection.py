"""The selection table: each seed's test-track l2 under every rule of ``loop.select``.

Protocol 3 on, a run tests the pi_i of each selection rule (runs.select, the summary's
``selections``): ``validation``, the paper's "best pi_i over the validation set";
``closed_loop``, the best drive on the train track from a seed stream of its own; ``last``,
pi_N. This table shows them seed by seed, so a reader sees which seeds a mean rests on and
what each rule picked, without rerunning anything: per algorithm, one row per seed (the
test-track l2, mean over the test tracks, with the iteration the rule chose), then the mean
± the 95% t-interval over its seeds. The off-road column is under the paper's rule.

Runs made before protocol 3 have no ``selections``: the table leaves them out and names them
in a note, and a folder with none at all has no table (report.build skips it).
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from sdagger_cli.report.fmt import fmt_ci, fmt_float, seed_ranges
from sdagger_cli.report.names import display_name
from sdagger_cli.report.paired import mean_over_tracks
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import mean_ci
from sdagger_cli.report.table import Table, frame
from sdagger_cli.runs.records import SELECTIONS

RULE_HEADERS = {"validation": "validation (the paper's)", "closed_loop": "closed loop",
                "last": "last"}
"""Each rule of :data:`SELECTIONS` as the table's header names it."""


def has_selections(runs: dict[str, Sequence[Run]]) -> bool:
    """Whether any run's summary holds the pi_i of each selection rule (protocol 3 on)."""
    return any(run.summary.get("selections") for found in runs.values() for run in found)


def chosen(run: Run, rule: str) -> tuple[int, float, float]:
    """(the iteration ``rule`` chose, its test-track l2 and off-road events per km, each a
    mean over the test tracks) of a run with selections."""
    entry = run.summary["selections"][rule]
    return (int(entry["iteration"]), mean_over_tracks(entry["test"], "mean_l2"),
            mean_over_tracks(entry["test"], "offroad_per_km"))


def _cell(iteration: int, l2: float) -> str:
    return f"{fmt_float(l2, 3)} (π{iteration})"


def selection_table(runs: dict[str, Sequence[Run]]) -> Table:
    """Per algorithm and seed: :func:`chosen` under each rule (module docstring)."""
    header = ["Algorithm", "seed", *(RULE_HEADERS[r] for r in SELECTIONS),
              "off-road/km (validation)"]
    rows, data, rules = [], [], set()
    without = {algo: sorted(run.seed for run in found if not run.summary.get("selections"))
               for algo, found in runs.items()}
    without = {algo: seeds for algo, seeds in without.items() if seeds}
    for algo, found in runs.items():
        found = [run for run in found if run.summary.get("selections")]
        if not found:
            continue
        rules.add(len(rows))
        per_rule = {rule: [] for rule in SELECTIONS}
        offroad = []
        for run in sorted(found, key=lambda r: r.seed):
            cells = []
            for rule in SELECTIONS:
                iteration, l2, off = chosen(run, rule)
                per_rule[rule].append(l2)
                cells.append(_cell(iteration, l2))
                data.append({"algo": algo, "seed": run.seed, "rule": rule,
                             "iteration": iteration,
                             "test_l2": fmt_float(l2, 4), "offroad_per_km": fmt_float(off, 4)})
                if rule == "validation":
                    offroad.append(off)
            rows.append([display_name(algo), str(run.seed), *cells, fmt_float(offroad[-1], 3)])
        means = [mean_ci(per_rule[rule]) for rule in SELECTIONS]
        rows.append([display_name(algo), f"mean (n={means[0][2]})",
                     *(fmt_ci(m, h, 3) for m, h, _ in means), fmt_ci(*mean_ci(offroad)[:2], 3)])
    notes = ["Each run tests the pi_i each rule of loop.select chose (validation: the paper's "
             "best over the validation set; closed loop: the best train-track drive, from a "
             "seed stream of its own; last: pi_N). Cell: test-track l2, mean over the test "
             "tracks (πi: the iteration chosen); per algorithm, its seeds, then their mean "
             "± the 95% t-interval. The off-road column (events per km) is of the paper's "
             "rule's pi_i."]
    if without:
        notes.append("Left out, made before protocol 3 and so without selections: " + "; ".join(
            f"{display_name(algo)} seeds {seed_ranges(seeds)}" for algo, seeds in without.items())
            + ".")
    return Table("selection_table", "Test-track l2 under each selection rule, seed by seed",
                 notes, frame(header, rows),
                 pd.DataFrame(data, columns=["algo", "seed", "rule", "iteration", "test_l2",
                                             "offroad_per_km"]), rules=rules - {0})
