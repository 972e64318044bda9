"""What the labels cost, as report tables and the lines behind them:

- :func:`iterations_table`: every algorithm's aggregation rounds: labels per true class,
  rollout steps, |D_i| and the round's beta or hand-over threshold;
- :func:`summary_table`: budget and cost per algorithm;
- :func:`capped_warnings`: one line per run with a round that ended on the step cap, for the
  report's index.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.report.fmt import fmt_ci, fmt_count, fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run, mean_over_seeds
from sdagger_cli.report.stats import NAN, mean, mean_ci
from sdagger_cli.report.table import Table, frame
from sdagger_cli.report.tables import seeds_note


def capped_iterations(run: Run) -> list[int]:
    """Iterations of ``run`` that ended on ``loop.max_rollout_steps`` before their T queries."""
    capped = run.frame["capped"]
    return [int(i) for i in capped.index[capped == 1]]


def _capped_count(run: Run) -> float:
    """How many iterations ended on the step cap; NaN for a run without a ``capped`` column."""
    return float(len(capped_iterations(run))) if run.frame["capped"].notna().any() else NAN


def capped_warnings(runs: dict[str, list[Run]]) -> list[str]:
    """One WARNING line per run with an iteration that ended on the step cap."""
    lines = []
    for algo, algo_runs in runs.items():
        for run in algo_runs:
            capped = capped_iterations(run)
            if capped:
                noun = "iteration" if len(capped) == 1 else "iterations"
                lines.append(f"WARNING: {algo} seed {run.seed} ended {noun} "
                             f"{', '.join(map(str, capped))} on the step cap "
                             "(loop.max_rollout_steps); its budget was not spent")
    return lines


def _per_query(run: Run, numerator: pd.Series) -> float:
    """sum(numerator) / sum(queries) over aggregations 1..N with both defined; NaN if 0."""
    rounds = run.frame.index >= 1
    queries = run.frame.loc[rounds, "queries"]
    numerator = numerator[rounds]
    ok = numerator.notna() & queries.notna() & (queries > 0)
    total = float(queries[ok].sum())
    return math.fsum(numerator[ok]) / total if total else NAN


def query_unsafe_share(run: Run) -> float:
    """The truly unsafe share of all the run's queries (those not of true class 'safe')."""
    return _per_query(run, run.frame["queries"] - run.frame["queries_true_safe"])


def steps_per_query(run: Run) -> float:
    """Car-steps driven in the aggregation rollouts per label added."""
    return _per_query(run, run.frame["rollout_steps"])


def detector_auroc(run: Run) -> float:
    """Mean AUROC of the unsafe detectors of pi_0..pi_{N-1}, the policies that aggregate."""
    frame = run.frame
    return mean(frame.loc[frame.index < run.final_iteration, "detector_auroc"])


def _capped_text(algo_runs: Sequence[Run]) -> str:
    """The capped iterations per seed, e.g. ``s0:3;7 s1:5`` (seeds without any left out)."""
    return " ".join(f"s{run.seed}:" + ";".join(map(str, capped_iterations(run)))
                    for run in algo_runs if capped_iterations(run))


ROUND_COLUMNS = ("queries", *(f"queries_true_{c}" for c in CLASS_NAMES), "rollout_steps",
                 "dataset_size", "beta", "threshold")


def iterations_table(runs: dict[str, list[Run]]) -> Table:
    """Every algorithm's iterations: what each round's labels were, what they cost, |D_i|."""
    header = ["Algorithm", "Iter.", "queries", *(f"true {c}" for c in CLASS_NAMES),
              "rollout steps", "dataset size", "β", "threshold", "capped", "n"]
    csv_header = ["algo", "iteration", *ROUND_COLUMNS, "capped_seeds", "n"]
    digits = {"beta": 3, "threshold": 3}
    shown, bold, data, rules = [], [], [], set()
    for algo, algo_runs in runs.items():
        means = mean_over_seeds(algo_runs, ROUND_COLUMNS)
        if shown:
            rules.add(len(shown))
        for position, iteration in enumerate(means.index):
            cells = [fmt_float(means.at[iteration, c], digits[c]) if c in digits
                     else fmt_count(means.at[iteration, c]) for c in ROUND_COLUMNS]
            flags = [run.value(iteration, "capped") for run in algo_runs]
            flags = [flag for flag in flags if math.isfinite(flag)]
            capped = fmt_count(sum(flags)) if flags else ""
            name = display_name(algo) if position == 0 else ""
            seeds = str(sum(iteration in run.iterations for run in algo_runs))
            shown.append([name, str(iteration), *cells, capped, seeds])
            bold.append([False] * (len(header) - 2) + [bool(flags) and sum(flags) > 0, False])
            data.append([algo, str(iteration), *cells, capped, seeds])
    notes = [
        "Per algorithm and iteration, mean over its seeds. Iteration 0 is the initial "
        "learner π0 (no labels yet; its dataset is D0); iteration i >= 1 is aggregation "
        "round i. queries: labels added; true <class>: those labels by the queried state's "
        "true trajectory class (the expert's label); 'true safe': states where the learner's "
        "own action was already safe (scaled l2 <= tau_safe); rollout steps: car-steps "
        "driven to spend them; dataset size: |D_i| after the round (samples, every camera); "
        "β: DAgger's mixing probability; threshold: the round's hand-over threshold "
        "(P(unsafe) or doubt); capped: seeds whose round ended on the step cap "
        "loop.max_rollout_steps (bold when any); n: the seeds with that iteration.",
        *(seeds_note(algo, algo_runs) for algo, algo_runs in runs.items()),
    ]
    return Table("iterations_table", "Aggregation rounds: labels by true class and their cost",
                 notes, frame(header, shown), frame(csv_header, data),
                 bold=np.array(bold, dtype=bool), rules=rules)


def _own_drive_labels(run: Run) -> float:
    """The run's expert labels of own drives for its detector (algo.detector=own_drive; 0 for
    a record without the column)."""
    total = run.total("detector_labels")
    return 0.0 if math.isnan(total) else total


def summary_table(runs: dict[str, list[Run]]) -> Table:
    """Budget and cost per algorithm: queries and what they bought, capped iterations, l2."""
    header = ["Algorithm", "seeds", "n", "queries", "of them own-drive labels", "expert calls",
              "hand-overs", "rollout steps",
              "capped", "capped iterations", "unsafe share of queries", "steps/query",
              "detector AUROC", "π0 unsafe share (val)", "π0 unsafe share (drive)",
              "best iteration", "final dataset size", "final eval l2", "final off-road/km",
              "wall s"]
    csv_header = ["algo", "seeds", "n", "queries_total", "detector_labels_total", "expert_calls",
                  "handovers",
                  "rollout_steps_total", "capped_count", "capped_iterations",
                  "query_unsafe_share", "steps_per_query", "detector_auroc_mean",
                  "pi0_val_unsafe_share", "pi0_eval_unsafe_share", "best_iteration",
                  "dataset_size_final", "final_eval_mean_l2", "final_eval_mean_l2_ci95",
                  "final_eval_offroad_per_km", "wall_s"]
    shown, bold, data = [], [], []
    for algo, algo_runs in runs.items():
        def over(value, algo_runs=algo_runs) -> float:
            return mean(value(run) for run in algo_runs)

        def last(column: str, algo_runs=algo_runs) -> float:
            return mean(run.value(run.final_iteration, column) for run in algo_runs)

        queries = over(lambda run: run.summary["queries_total"] if math.isfinite(
            run.summary["queries_total"]) else run.total("queries"))
        calls, handovers = (over(lambda run, c=c: run.total(c))
                            for c in ("expert_calls", "handovers"))
        capped = over(_capped_count)
        cells = [
            ";".join(str(run.seed) for run in algo_runs), str(len(algo_runs)),
            fmt_count(queries), fmt_count(over(_own_drive_labels)), fmt_count(calls),
            fmt_count(handovers),
            fmt_count(over(lambda run: run.total("rollout_steps", first=1))),
            fmt_count(capped), _capped_text(algo_runs),
            fmt_float(over(query_unsafe_share), 3),
            fmt_float(over(steps_per_query), 1),
            fmt_float(over(detector_auroc), 3),
            fmt_float(over(lambda run: run.value(0, "val_unsafe_share")), 3),
            fmt_float(over(lambda run: run.value(0, "eval_unsafe_share")), 3),
            ";".join(fmt_count(run.summary["best_iteration"]) for run in algo_runs),
            fmt_count(last("dataset_size")),
        ]
        final_l2 = mean_ci(run.value(run.final_iteration, "eval_mean_l2") for run in algo_runs)
        tail = [fmt_float(last("eval_offroad_per_km"), 3),
                fmt_float(over(lambda run: run.summary["wall_s"] if math.isfinite(
                    run.summary["wall_s"]) else run.total("wall_s")), 1)]
        shown.append([display_name(algo), *cells, fmt_ci(*final_l2[:2], 4), *tail])
        bold.append([capped > 0 and name in ("capped", "capped iterations") for name in header])
        data.append([algo, *cells, fmt_float(final_l2[0], 4), fmt_float(final_l2[1], 4), *tail])
    notes = [
        "Per algorithm, mean over its n seeds: expert labels of the budget (queries; of them "
        "own-drive labels, which train the detector under algo.detector=own_drive and are "
        "kept out of D_i), expert calls made only "
        "to decide, hand-overs of control, car-steps driven in the aggregation rollouts, the "
        "dataset size |D_N| after the last round and the closed-loop figures of the last "
        "iteration's policy on the train track (± 95% t-interval).",
        "capped: iterations that ended on the step cap loop.max_rollout_steps before spending "
        "their T queries (bold when any; listed per seed, e.g. s1:3;7 for seed 1's "
        "iterations 3 and 7). Unsafe share of queries: the truly unsafe share (scaled l2 > "
        "tau_safe) of all labels of iterations 1..N; steps/query: car-steps of the "
        "aggregation rollouts per label; "
        "detector AUROC: of the unsafe detector P(unsafe) = 1 - P(safe) on the states each "
        "policy reaches driving alone, mean over π0..π(N-1), the policies that drive "
        "aggregation; π0 unsafe share: of the validation set and of π0's own drive.",
        *capped_warnings(runs),
    ]
    return Table("summary_table", "Budget and cost per algorithm", notes, frame(header, shown),
                 frame(csv_header, data), bold=np.array(bold, dtype=bool))
