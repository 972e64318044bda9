"""Labels to repair: the paper's title, "sample efficient", made a number (project issue 40).

For each run: the expert labels it spent (queries and own-drive labels, ``IterationRow.spent``,
summed over rounds 1..i) until the first pi_i whose train-track eval l2 falls below
:data:`REPAIR_TARGET_L2`; 0 when pi_0 already does. A run that never gets there is censored at
what it spent in all, and never counted as if it had reached the target at its budget.

The target is the noise-injected regime's level: the median train-track eval l2 of the last
pi_N over the 80 runs of protocol 2's ten-seed study (``results/paper``, all eight algorithms),
0.3137. So "repaired" means: as close to the expert, driving alone, as protocol 2's learners
ended.

Selective against SafeDAgger is read by the sign test over paired seeds (scipy.stats.binomtest,
two-sided): a seed counts for the algorithm that reached the target with fewer labels, or
reached it where the other did not; a seed where neither did, or both with the same labels, is
a tie and drops out. A t-interval does not apply to censored counts, so this row, unlike the
paired table's, is a sign test; its null is "each is as likely to need fewer labels".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd
from scipy import stats as scipy_stats

from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run
from sdagger_cli.report.table import Table, frame

REPAIR_TARGET_L2 = 0.3137
"""The median last train-track eval l2 of protocol 2's ten-seed study (module docstring):
0.3137485 over its 80 runs; docs/results.md, "Labels to repair", gives the command."""


def labels_to_repair(run: Run, target: float = REPAIR_TARGET_L2) -> tuple[int, bool]:
    """(labels spent until the first pi_i below ``target``, True) or (every label the run
    spent, False: censored)."""
    spent = 0
    for row in run.rows:
        spent += row.spent if row.iteration else 0
        if row.eval_mean_l2 is not None and row.eval_mean_l2 < target:
            return spent, True
    return spent, False


def _shown(labels: int, reached: bool) -> str:
    return f"{labels}" if reached else f">{labels}"


def _median(values: list[tuple[int, bool]]) -> str:
    """The median over seeds, a censored seed counting as more than any reached one; "not
    reached" when the median falls on a censored seed."""
    ordered = sorted(values, key=lambda v: (not v[1], v[0]))
    n = len(ordered)
    middle = ordered[(n - 1) // 2: n // 2 + 1]
    if not all(reached for _, reached in middle):
        return "not reached"
    return f"{sum(labels for labels, _ in middle) / len(middle):g}"


def sign_test(ours: dict[int, tuple[int, bool]], theirs: dict[int, tuple[int, bool]]
              ) -> tuple[int, int, int, float]:
    """(seeds ours needed fewer labels, seeds theirs did, ties, two-sided sign-test p) over
    the seeds both ran (module docstring)."""
    wins = losses = ties = 0
    for seed in sorted(ours.keys() & theirs.keys()):
        (a, a_reached), (b, b_reached) = ours[seed], theirs[seed]
        if a_reached and (not b_reached or a < b):
            wins += 1
        elif b_reached and (not a_reached or b < a):
            losses += 1
        else:
            ties += 1
    p = scipy_stats.binomtest(wins, wins + losses).pvalue if wins + losses else math.nan
    return wins, losses, ties, float(p)


def repair_table(runs: dict[str, Sequence[Run]]) -> Table:
    """Per algorithm: its seeds' labels to repair (:func:`labels_to_repair`), how many reached
    the target and the median; then Selective against SafeDAgger (:func:`sign_test`)."""
    header = ["Algorithm", "reached", "median labels", "per seed"]
    rows, data = [], []
    per_algo = {algo: {run.seed: labels_to_repair(run) for run in found}
                for algo, found in runs.items()}
    for algo, seeds in per_algo.items():
        values = list(seeds.values())
        reached = sum(r for _, r in values)
        rows.append([display_name(algo), f"{reached} of {len(values)}", _median(values),
                     ", ".join(f"{s}: {_shown(*seeds[s])}" for s in sorted(seeds))])
        data += [{"algo": algo, "seed": s, "labels": seeds[s][0], "reached": seeds[s][1]}
                 for s in sorted(seeds)]
    notes = [f"The expert labels each run spent until its first pi_i with train-track eval l2 "
             f"below {REPAIR_TARGET_L2} (protocol 2's median last iterate; 0: pi_0 already "
             "was), per seed (seed: labels); >N: never, N labels spent in all (censored, not "
             "counted as reached). The median counts a censored seed above every reached one."]
    if {"selective", "safedagger"} <= per_algo.keys():
        wins, losses, ties, p = sign_test(per_algo["selective"], per_algo["safedagger"])
        verdict = ("no seed separates them" if math.isnan(p) else "inconclusive"
                   if not p < 0.05 else
                   "Selective needs fewer" if wins > losses else "SafeDAgger needs fewer")
        shown_p = "" if math.isnan(p) else f"; p {p:.3f}"
        notes.append(f"Selective SafeDAgger against SafeDAgger, paired by seed (sign test, "
                     f"two-sided): Selective fewer labels in {wins} seeds, SafeDAgger in "
                     f"{losses}, {ties} tied or neither reached{shown_p}: {verdict}.")
    return Table("repair_table", "Labels to repair: expert labels until the train-track l2 "
                 "reaches protocol 2's level", notes, frame(header, rows),
                 pd.DataFrame(data, columns=["algo", "seed", "labels", "reached"]))
