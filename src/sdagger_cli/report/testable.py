"""Whether two algorithms' runs can test a claim about their difference at all.

The paper compares its gates "limited to the same number of calls to the expert". A
comparison is untestable, not inconclusive, when:

- either side's runs spent under :data:`BUDGET_FLOOR` of their budget (N x T labels a run,
  the own-drive labels counted; ``IterationRow.spent``): a gate that barely fires forfeits the
  budget the claim is about;
- the paired runs are identical row for row at some seed: the difference there is zero by
  construction (two gates that never fired drive the same learner), not measured.

"inconclusive at n seeds" would say a test was made and did not decide; the claims table
reads "untestable: <the reason>" instead (report.claims).

Under ``loop.protocol=budget`` a round's last labels may come from the fill, which queries
every state once no more car-steps remain than labels (algorithms.budget): those labels are
spent, but no gate chose them. A comparison stays testable, and its row names the share the
fill supplied to each side that had more than :data:`FILL_NOTE` (:func:`fill_note`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sdagger_cli.report.fmt import seed_ranges
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run

BUDGET_FLOOR = 0.9
"""The share of its budget a side must spend for its comparison to be testable."""
FILL_NOTE = 0.05
"""The share of a side's labels the fill supplied above which the claims row names it."""
METRIC_COLUMNS = ("queries", "detector_labels", "rollout_steps", "dataset_size",
                  "val_mean_l2", "eval_mean_l2", "eval_offroad_per_km", "eval_distance_m")
"""The row columns two runs must share, row for row, to be the same run (with the test-track
l2 of their summaries)."""


def budget_share(runs: Sequence[Run]) -> float:
    """The labels ``runs`` spent in rounds 1..N over their budget, N x T each (from each run's
    config.yaml); NaN where no run records its budget."""
    spent = budget = 0
    for run in runs:
        loop = run.config.get("loop", {})
        if "iterations" not in loop or "queries_per_iteration" not in loop:
            continue
        budget += loop["iterations"] * loop["queries_per_iteration"]
        spent += sum(row.spent for row in run.rows if row.iteration)
    return spent / budget if budget else math.nan


def fill_share(runs: Sequence[Run]) -> float:
    """The share of the labels ``runs`` spent in rounds 1..N that a budget-matched round's fill
    supplied (the rows' ``budget_filled``); 0 where no row records a fill."""
    spent = filled = 0
    for run in runs:
        for row in run.rows[1:]:
            spent += row.spent
            filled += row.extra.get("budget_filled") or 0
    return filled / spent if spent else 0.0


def fill_note(sides: Sequence[tuple[str, Sequence[Run]]]) -> str:
    """"; the fill supplied 28% of A's labels and 1% of B's" for the sides whose fill share
    exceeds :data:`FILL_NOTE` (every side named then), or "" (module docstring)."""
    shares = [(algo, fill_share(runs)) for algo, runs in sides]
    if all(share <= FILL_NOTE for _, share in shares):
        return ""
    return "; the fill supplied " + " and ".join(
        f"{share:.0%} of {display_name(algo)}'s labels" for algo, share in shares)


def identical(first: Run, second: Run) -> bool:
    """Whether two runs are the same run: every row equal in :data:`METRIC_COLUMNS` and the
    same test-track l2."""
    if len(first.rows) != len(second.rows):
        return False
    if first.summary.get("test_mean_l2") != second.summary.get("test_mean_l2"):
        return False
    return all(a.value(column) == b.value(column) for a, b in zip(first.rows, second.rows,
                                                                   strict=True)
               for column in METRIC_COLUMNS)


def untestable(first: tuple[str, Sequence[Run]], second: tuple[str, Sequence[Run]]
               ) -> str | None:
    """'untestable: <reasons>' for the comparison of two (algorithm, runs) sides (module
    docstring), or None when it can be tested."""
    reasons = []
    short = [(algo, share) for algo, runs in (first, second)
             if (share := budget_share(runs)) < BUDGET_FLOOR]
    if short:
        reasons.append(" and ".join(f"{display_name(algo)} spent {share:.0%}"
                                    for algo, share in short)
                       + f" of {'its' if len(short) == 1 else 'their'} budget")
    theirs = {run.seed: run for run in second[1]}
    same = sorted(run.seed for run in first[1] if run.seed in theirs
                  and identical(run, theirs[run.seed]))
    if same:
        reasons.append(f"identical row for row at seed{'s' if len(same) > 1 else ''} "
                       f"{seed_ranges(same)}")
    return f"untestable: {'; '.join(reasons)}" if reasons else None
