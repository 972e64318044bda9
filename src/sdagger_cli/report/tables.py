"""The report's tables, each a :class:`~sdagger_cli.report.table.Table` of the runs.

- :func:`query_table`: paper table "Query to expert", Selective SafeDAgger's labels per
  class it predicted, SafeDAgger's in total, the paper's beside;
- :func:`weakness_table`: "Coefficient of weakness for each class", dominant ones in bold;
- :func:`unseen_tracks_table`: "Mean l2-Norm on Unseen Test Track", mean ± 95% CI (n);
- :func:`iterations_table`: every algorithm's aggregation rounds: labels per true class,
  rollout steps, |D_i| and the round's beta or hand-over threshold;
- :func:`summary_table`: budget and cost per algorithm;
- :func:`gates_table`: what each gate did: its take-overs by rule, hand-backs, thresholds and
  an algorithm's own logged plan (runs.records' takeovers_<rule> and plan_<key> columns).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES
from sdagger_cli.report import paper_values as paper
from sdagger_cli.report.fmt import fmt_ci, fmt_ci_n, fmt_count, fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run, mean_over_seeds
from sdagger_cli.report.stats import NAN, best, mean, mean_ci
from sdagger_cli.report.table import Table, frame


def _seeds_note(algo: str, runs: Sequence[Run]) -> str:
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
        _seeds_note("selective", selective),
        _seeds_note("safedagger", safedagger) if safedagger else "SafeDAgger: no runs.",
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
        _seeds_note("selective", selective)
        + (" Bold marks the two largest mean coefficients." if len(selective) > 1 else ""),
    ]
    return Table("weakness_table", "Coefficient of weakness for each class "
                 "(maneuver classes, safe and unsafe samples)", notes, frame(header, shown),
                 frame(csv_header, data), bold=_mask(bold))


def _mask(bold: list[list[bool]]) -> np.ndarray:
    return np.array(bold, dtype=bool)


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
        *(_seeds_note(algo, runs[algo]) for algo in algos),
    ]
    return Table("test_tracks_table", "Mean l2-Norm on Unseen Test Track", notes,
                 frame(header, shown), frame(csv_header, data), bold=_mask(bold))


# ---------------------------------------------------------------- cost of the labels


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
        *(_seeds_note(algo, algo_runs) for algo, algo_runs in runs.items()),
    ]
    return Table("iterations_table", "Aggregation rounds: labels by true class and their cost",
                 notes, frame(header, shown), frame(csv_header, data), bold=_mask(bold),
                 rules=rules)


def _own_drive_labels(run: Run) -> float:
    """The run's expert labels of own drives for its detector (algo.detector=own_drive; 0 for
    a file of before the column)."""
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
                 frame(csv_header, data), bold=_mask(bold))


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
