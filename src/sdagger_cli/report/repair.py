"""Labels to repair: the paper's title, "sample efficient", made a number.

The target (:func:`repair_target`) is measured under the evaluation of the runs it judges: the
median, over the folder's DAgger runs, of the last iterate pi_N's train-track eval l2 (the last
row's ``eval_mean_l2``): the level that the learner of the premise, which queries every state
it visits, ends at, driving alone in the same evaluation (protocol 4: 16 cars x 625 steps). A
folder without DAgger runs takes the median over its runs, controls left out
(``names.is_control``: each re-runs a learner with one ingredient changed). A median over
every run, BC's included, would sit among BC's runaways and call half of BC's seeds
repaired.

A run is repaired at iteration i when pi_i's train-track eval l2 is below the target and
either pi_{i+1}'s is too, or pi_i is the run's selected policy (``best_iteration``, the pi_i
that ``loop.select`` chose): one noisy dip that the next iterate undoes is no repair. Its
labels to repair are the expert labels spent in rounds 1..i (queries and own-drive labels,
``IterationRow.spent``), 0 when pi_0 already is. A run that never gets there is censored at
what it spent in all, and never counted as if it had reached the target at its budget.

The share of the random-to-oracle gap closed (:func:`gap_shares`) places each algorithm
between the two reference gates, ``random`` and ``oracle`` (not deployable): (random - algo)
/ (random - oracle) of the mean test-track l2 over each one's seeds, under the paper's
selection (the best pi_i on the validation set). It is a ratio of means, not a paired
interval, and is shown only when both references ran and oracle's mean is below random's.

Two algorithms are read against each other by the sign test over paired seeds
(:data:`SIGN_TESTS`, scipy.stats.binomtest, two-sided): a seed counts for the algorithm that
reached the target with fewer labels, or reached it where the other did not; a seed where
neither did, or both with the same labels, is a tie and drops out. A t-interval does not apply
to censored counts, so these rows, unlike the paired table's, are sign tests; the null is
"each is as likely to need fewer labels".
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from sdagger_cli.report.fmt import fmt_float
from sdagger_cli.report.names import display_name, is_control
from sdagger_cli.report.paired import mean_test_l2, selected_mean
from sdagger_cli.report.read import Run
from sdagger_cli.report.table import Table, frame

RANDOM, ORACLE = "random", "oracle"
"""The reference gates of the gap share: queries at random, and by the true class."""

SIGN_TESTS = (("selective", "safedagger"), ("safedagger", RANDOM), ("selective", RANDOM))
"""The pairs read by the sign test, (ours, theirs), each where both ran: the paper's claim,
then each gated learner against the random gate."""


def _last_l2(run: Run) -> float | None:
    return run.rows[-1].eval_mean_l2 if run.rows else None


def repair_target(runs: dict[str, Sequence[Run]]) -> float:
    """The median of the folder's DAgger runs' last pi_N train-track eval l2, or without them
    of every run's, controls left out (module docstring); NaN where no run has one."""
    def values(keep) -> list[float]:
        return [v for algo, found in runs.items() if keep(algo) for run in found
                if (v := _last_l2(run)) is not None and math.isfinite(v)]
    found = (values(lambda algo: algo == REPAIR_REFERENCE)
             or values(lambda algo: not is_control(algo)) or values(lambda algo: True))
    return float(statistics.median(found)) if found else math.nan


REPAIR_REFERENCE = "dagger"
"""The algorithm whose last iterates set the repair target (module docstring)."""


def selected_iteration(run: Run) -> int | None:
    """The pi_i that ``loop.select`` chose (summary's ``best_iteration``); None without one."""
    best = run.summary.get("best_iteration")
    return None if best is None else int(best)


def labels_to_repair(run: Run, target: float) -> tuple[int, bool]:
    """(labels spent in rounds 1..i of the first iteration i the run is repaired at, True)
    or (every label the run spent, False: censored) (module docstring)."""
    below = [row.eval_mean_l2 is not None and row.eval_mean_l2 < target for row in run.rows]
    best = selected_iteration(run)
    spent = 0
    for k, row in enumerate(run.rows):
        spent += row.spent if row.iteration else 0
        if below[k] and ((k + 1 < len(below) and below[k + 1]) or row.iteration == best):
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


def _sign_test_note(ours: str, theirs: str, per_algo: dict[str, dict[int, tuple[int, bool]]]
                    ) -> str:
    wins, losses, ties, p = sign_test(per_algo[ours], per_algo[theirs])
    a, b = display_name(ours), display_name(theirs)
    verdict = ("no seed separates them" if math.isnan(p) else "inconclusive"
               if not p < 0.05 else f"{a} needs fewer" if wins > losses else f"{b} needs fewer")
    shown_p = "" if math.isnan(p) else f"; p {p:.3f}"
    return (f"{a} against {b}, paired by seed (sign test, two-sided): {a} fewer labels in "
            f"{wins} seeds, {b} in {losses}, {ties} tied or neither reached{shown_p}: "
            f"{verdict}.")


def paper_test_l2(run: Run) -> float:
    """The run's test-track l2, mean over the tracks, of the pi_i the paper's rule chose (the
    validation set's best: ``selections`` where the run has them, else the only rule)."""
    if run.summary.get("selections"):
        return selected_mean("validation", "mean_l2")(run)
    return mean_test_l2(run)


def gap_shares(runs: dict[str, Sequence[Run]]) -> dict[str, float]:
    """Per algorithm, the share of the random-to-oracle gap closed (module docstring); empty
    unless both references ran and oracle's mean test-track l2 is below random's."""
    if not (runs.get(RANDOM) and runs.get(ORACLE)):
        return {}
    means = {algo: float(np.mean([paper_test_l2(run) for run in found]))
             for algo, found in runs.items() if found}
    if not means[ORACLE] < means[RANDOM]:
        return {}
    gap = means[RANDOM] - means[ORACLE]
    return {algo: (means[RANDOM] - mean) / gap for algo, mean in means.items()}


def repair_table(runs: dict[str, Sequence[Run]]) -> Table:
    """Per algorithm: its seeds' labels to repair (:func:`labels_to_repair`) under the
    folder's :func:`repair_target`, how many reached it, the median and the share of the
    random-to-oracle gap closed (:func:`gap_shares`); then the :data:`SIGN_TESTS`."""
    target = repair_target(runs)
    shares = gap_shares(runs)
    header = ["Algorithm", "reached", "median labels", "gap closed", "per seed"]
    rows, data = [], []
    per_algo = {algo: {run.seed: labels_to_repair(run, target) for run in found}
                for algo, found in runs.items()}
    for algo, seeds in per_algo.items():
        values = list(seeds.values())
        reached = sum(r for _, r in values)
        share = fmt_float(shares[algo], 2) if algo in shares else "–"
        rows.append([display_name(algo), f"{reached} of {len(values)}", _median(values), share,
                     ", ".join(f"{s}: {_shown(*seeds[s])}" for s in sorted(seeds))])
        data += [{"algo": algo, "seed": s, "labels": seeds[s][0], "reached": seeds[s][1],
                  "target_l2": fmt_float(target, 6),
                  "gap_closed": fmt_float(shares[algo], 4) if algo in shares else ""}
                 for s in sorted(seeds)]
    reference = len(runs.get(REPAIR_REFERENCE, []))
    learners = sum(len(found) for algo, found in runs.items() if not is_control(algo))
    source = (f"of DAgger's last pi_N over its {reference} runs" if reference else
              f"of the last pi_N over the folder's {learners} runs, controls left out")
    notes = [f"The target, {fmt_float(target, 4)}, is this folder's median train-track eval l2 "
             f"{source} (under this folder's evaluation). "
             "Per seed (seed: "
             "labels): the expert labels spent until the first pi_i below the target whose "
             "next iterate pi_{i+1} is below it too, or which is the run's selected policy (0: "
             "pi_0 already was); >N: never, N labels spent in all (censored, not counted as "
             "reached). The median counts a censored seed above every reached one."]
    notes += [_sign_test_note(ours, theirs, per_algo) for ours, theirs in SIGN_TESTS
              if {ours, theirs} <= per_algo.keys()]
    notes.append("Gap closed: (random - algorithm) / (random - oracle) of the mean test-track "
                 "l2 over each one's seeds, under the paper's selection; a ratio of means, not "
                 "a paired interval." + ("" if shares else " –: not both of the random and "
                                         "oracle gates ran, or oracle's mean is not below "
                                         "random's."))
    return Table("repair_table", "Labels to repair: expert labels until the train-track l2 "
                 "stays below DAgger's median last iterate", notes, frame(header, rows),
                 pd.DataFrame(data, columns=["algo", "seed", "labels", "reached", "target_l2",
                                             "gap_closed"]))
