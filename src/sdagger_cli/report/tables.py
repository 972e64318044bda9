"""The paper's tables, each a :class:`~sdagger_cli.report.table.Table` of the runs, with the
published values beside ours (:mod:`sdagger_cli.report.paper_values`):

- :func:`query_table`: paper table "Query to expert", Selective SafeDAgger's labels per
  class it predicted, SafeDAgger's in total, the paper's beside;
- :func:`weakness_table`: "Coefficient of weakness for each class", dominant ones in bold;
- :func:`unseen_tracks_table`: "Mean l2-Norm on Unseen Test Track", mean ± 95% CI (n).

What the labels cost is in :mod:`sdagger_cli.report.budget`, what each gate did in
:mod:`sdagger_cli.report.gates`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from sdagger_cli.labels import UNSAFE_CLASS_NAMES
from sdagger_cli.report import paper_values as paper
from sdagger_cli.report.fmt import fmt_ci_n, fmt_count, fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run, mean_over_seeds
from sdagger_cli.report.stats import NAN, best, mean, mean_ci
from sdagger_cli.report.table import Table, frame


def seeds_note(algo: str, runs: Sequence[Run]) -> str:
    """A table note: which seeds the algorithm's numbers are over."""
    seeds = ", ".join(str(run.seed) for run in runs)
    what = "one seed" if len(runs) == 1 else f"mean over {len(runs)} seeds"
    return f"{display_name(algo)}: {what} (seed {seeds})."


def _at(means: pd.DataFrame, iteration: int, column: str) -> float:
    return float(means.at[iteration, column]) if iteration in means.index else NAN


def query_table(runs: dict[str, list[Run]]) -> Table:
    """Paper table "Query to expert": selective's queries per unsafe class, SafeDAgger's total."""
    selective = runs["selective"]
    safedagger = runs.get("safedagger", [])
    iterations = sorted({i for run in selective + safedagger for i in run.iterations if i >= 1}
                        | set(paper.QUERY_SELECTIVE))
    classes = paper.PAPER_CLASSES
    header = ["Iteration", *classes, "Selective all", "SafeDAgger",
              *(f"paper {c}" for c in classes), "paper Selective all", "paper SafeDAgger"]
    csv_header = ["iteration", *(f"selective_{c}" for c in classes), "selective_all",
                  "safedagger", *(f"paper_selective_{c}" for c in classes),
                  "paper_selective_all", "paper_safedagger"]
    columns = [f"queries_{c}" for c in classes] + ["queries"]
    ours = mean_over_seeds(selective, columns)
    theirs_total = mean_over_seeds(safedagger, ["queries"])
    shown, data = [], []
    for iteration in iterations:
        values = [_at(ours, iteration, column) for column in columns]
        values.append(_at(theirs_total, iteration, "queries"))
        published = paper.QUERY_SELECTIVE.get(iteration)
        values += ([float(published[c]) for c in classes] + [float(sum(published.values()))]
                   if published else [NAN] * (len(classes) + 1))
        values.append(float(paper.QUERY_SAFEDAGGER.get(iteration, NAN)))
        cells = [fmt_count(v) for v in values]
        shown.append([f"Iteration {iteration}", *cells])
        data.append([str(iteration), *cells])
    totals = [mean(run.total(column) for run in selective) for column in columns]
    totals.append(mean(run.total("queries") for run in safedagger))
    totals += [NAN] * len(classes) + [float(paper.QUERY_TOTAL_SELECTIVE),
                                      float(paper.QUERY_TOTAL_SAFEDAGGER)]
    cells = [fmt_count(v) for v in totals]
    shown.append(["Total", *cells])
    data.append(["total", *cells])
    notes = [
        "Labels added per iteration: Selective SafeDAgger by class (the class its classifier "
        "predicted when it queried; iterations_table and queries_per_class show the true "
        "classes), SafeDAgger in total; paper values beside.",
        seeds_note("selective", selective),
        seeds_note("safedagger", safedagger) if safedagger else "SafeDAgger: no runs.",
        "'Selective all' counts every label, a queried safe state included. Paper: its "
        "Total row is printed as 3200 for both; 'paper Selective all' per iteration is the "
        "row sum (Iteration 8 sums to 327 in the paper).",
    ]
    return Table("query_table", "Query to expert", notes, frame(header, shown),
                 frame(csv_header, data), rules={len(shown) - 1})


def _top_two(values: dict[str, float]) -> tuple[str, ...]:
    finite = [(value, -index, name) for index, (name, value) in enumerate(values.items())
              if math.isfinite(value)]
    return tuple(name for _, _, name in sorted(finite, reverse=True)[:2])


def weakness_table(runs: dict[str, list[Run]]) -> Table:
    """Paper table "Coefficient of weakness for each class", the two dominant ones in bold.

    Row k is the weakness of pi_{k-1}, the policy that drives aggregation k, as in the paper
    (the run's row k-1), over maneuver classes (safe and unsafe samples alike);
    ``dominant_logged`` is what the runner used in aggregation k (its row k).
    """
    selective = runs["selective"]
    policies = sorted({i for run in selective for i in run.iterations})
    iterations = sorted({i + 1 for i in policies} | set(paper.WEAKNESS))
    classes = UNSAFE_CLASS_NAMES
    means = mean_over_seeds(selective, [f"weakness_{c}" for c in classes])
    header = ["Iter.", "policy", *classes, *(f"paper {c}" for c in classes)]
    csv_header = ["iteration", "policy_iteration", *classes, "dominant", "dominant_logged",
                  *(f"paper_{c}" for c in classes), "paper_dominant"]
    shown, bold, data = [], [], []
    for iteration in iterations:
        policy = iteration - 1
        ours = {c: _at(means, policy, f"weakness_{c}") for c in classes}
        dominant = _top_two(ours)
        logged = " | ".join(text for run in selective
                            if (text := run.text(iteration, "dominant")))
        published = paper.WEAKNESS.get(iteration, {})
        paper_dominant = paper.WEAKNESS_DOMINANT.get(iteration, ())
        ours_text = [fmt_float(ours[c], 3) for c in classes]
        theirs_text = [fmt_float(published.get(c, NAN), 3) for c in classes]
        policy_text = f"π{policy}" if policy in policies else ""
        shown.append([str(iteration), policy_text, *ours_text, *theirs_text])
        bold.append([False, False, *(c in dominant for c in classes),
                     *(c in paper_dominant for c in classes)])
        data.append([str(iteration), str(policy) if policy_text else "", *ours_text,
                     ";".join(dominant) if policy_text else "", logged, *theirs_text,
                     ";".join(paper_dominant)])
    notes = [
        "Weakness c_i = (N_{L2,i} / N_i) * mu_{L2,i} (paper Eq. class_weak) over maneuver "
        "classes: mu, sigma, N_{L2,i} and N_i are over all validation samples of maneuver "
        "class i (safe and unsafe), not over its unsafe samples only. The two largest "
        "classes (bold) are dominant. Row k is the policy that drives aggregation k, "
        "π(k-1), as in the paper; dominant_logged (csv) is what the run used in aggregation k.",
        seeds_note("selective", selective)
        + (" Bold marks the two largest mean coefficients." if len(selective) > 1 else ""),
    ]
    return Table("weakness_table", "Coefficient of weakness for each class "
                 "(maneuver classes, safe and unsafe samples)", notes, frame(header, shown),
                 frame(csv_header, data), bold=np.array(bold, dtype=bool))


def unseen_tracks_table(runs: dict[str, list[Run]]) -> Table:
    """Paper table "Mean l2-Norm on Unseen Test Track", every algorithm, mean ± 95% CI."""
    algos = [algo for algo in runs
             if any(run.summary["test_mean_l2"] for run in runs[algo])]
    tracks = sorted({t for algo in algos for run in runs[algo] for t in
                     run.summary["test_mean_l2"]} | set(paper.TEST_TRACKS))
    paper_algos = ("selective", "safedagger")
    header = ["Track", *(display_name(a) for a in algos),
              *(f"paper {display_name(a)}" for a in paper_algos)]
    csv_header = ["track"]
    for algo in algos:
        csv_header += [f"{algo}_mean", f"{algo}_ci95", f"{algo}_n"]
    csv_header += [f"paper_{a}" for a in paper_algos]
    shown, bold, data = [], [], []
    for track in tracks:
        stats = [mean_ci(run.summary["test_mean_l2"].get(track, NAN) for run in runs[algo])
                 for algo in algos]
        published = paper.TEST_TRACKS.get(track, {})
        paper_best = min(published.values(), default=NAN)
        theirs = [fmt_float(published.get(a, NAN), 4) for a in paper_algos]
        shown.append([track, *(fmt_ci_n(m, h, n, 4) for m, h, n in stats), *theirs])
        bold.append([False, *best([m for m, _, _ in stats], [n for _, _, n in stats]),
                     *(published.get(a) == paper_best for a in paper_algos)])
        row = [track]
        for m, half, n in stats:
            row += [fmt_float(m, 4), fmt_float(half, 4), str(n)]
        data.append(row + theirs)
    notes = [
        "Mean l2 of the returned policy on each unseen test track: mean ± half-width of the "
        "95% t-interval over seeds (the mean alone for one seed), n its seeds; lowest in "
        "bold among the algorithms with the most seeds (never a one-seed mean; "
        "stats.best). The paper's tracks '1.'..'3. Test Track' are test1..test3.",
        *(seeds_note(algo, runs[algo]) for algo in algos),
    ]
    return Table("test_tracks_table", "Mean l2-Norm on Unseen Test Track", notes,
                 frame(header, shown), frame(csv_header, data), bold=np.array(bold, dtype=bool))
