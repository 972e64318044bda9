"""`sdagger report` on a fixture results tree: files, contents, CI, determinism, bad input."""

from __future__ import annotations

import ast
import csv
import dataclasses
import functools
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.colors import to_hex
from scipy import stats

import sdagger_cli.report
from sdagger_cli.algorithms import available, titles
from sdagger_cli.config.load import load_config, save_config
from sdagger_cli.config.schema import Config
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES
from sdagger_cli.learning.figures import ClosedLoopEvaluation, DetectorFigures
from sdagger_cli.report import paper_values
from sdagger_cli.report.build import write_report
from sdagger_cli.report.figures import (
    SAFE_STATE_COLOR,
    UNSAFE_STATE_COLOR,
    queries_per_class_figure,
    unsafe_map_figure,
)
from sdagger_cli.report.read import discover_runs
from sdagger_cli.report.stats import mean_ci
from sdagger_cli.report.tables import weakness_table
from sdagger_cli.runs import records
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir
from sdagger_cli.runs.select import choices

ALGOS = tuple(available())
"""Every registered algorithm: the report shows each, in the registry's order."""
SEEDS = (0, 1)
ITERATIONS = 3
QUERIES = 32
D0 = 100
TRACKS = ("test1", "test2", "test3")
STRESS_TRACKS = ("stress_tight", "stress_narrow")
NEW_FIELDS = ("queries_true", "rollout_steps", "rollout_offroad_events", "dataset_size",
              "beta", "threshold", "capped", "query_unsafe_share", "steps_per_query",
              "detector_precision", "detector_recall", "detector_auroc", "eval_unsafe_share",
              "val_unsafe_share")
"""The IterationRow fields an iterations file of before the protocol issue lacks."""
CAPPED = {("ensembledagger", 1): (1, 3)}
"""Iterations that end on the step cap, with 5 queries short of QUERIES."""
TABLES = ("query_table", "weakness_table", "test_tracks_table", "aggregate_table",
          "paired_table", "beyond_table", "claims_table", "selection_table",
          "iterations_table", "summary_table", "stress_table")
FIGURES = ("per_class_l2", "convergence", "paired_iterations", "detector_auroc",
           "queries_per_class", "unsafe_map", "closed_loop", "stress")
STATES = 40
"""Closed-loop evaluation states per iteration."""
STATE_ALGOS = ("selective", "bc")
"""The algorithms whose runs have evaluation states (unsafe_map draws few, so fast)."""


def write_states(run: RunDir, iteration: int, x, y, unsafe) -> None:
    """pi_i's closed-loop evaluation states, as the runner writes them (and, once the run has
    rows, its row's eval_unsafe_share to match)."""
    path = run.eval_states(iteration)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, x=np.asarray(x, np.float32), y=np.asarray(y, np.float32),
             unsafe=np.asarray(unsafe, bool), l2=np.where(unsafe, 0.9, 0.1).astype(np.float32))
    if run.iterations.exists():
        rows = records.read_iterations(run.iterations)
        rows[iteration].eval_unsafe_share = round(float(np.mean(unsafe)), 6)
        records.write_iterations(run.iterations, rows)


@functools.cache
def fixture_config(algo: str, iterations: int, queries: int, samples: int) -> Config:
    """The resolved config of a fixture run, as `sdagger run` records it."""
    return load_config([f"loop.iterations={iterations}", f"loop.queries_per_iteration={queries}",
                        f"eval.samples={samples}", "eval.cars=1",
                        f"loop.stress_tracks=[{','.join(STRESS_TRACKS)}]"], algo=algo)


def evaluation(**figures) -> ClosedLoopEvaluation:
    """A closed-loop evaluation as learning.evaluate returns it: ``figures`` and, for the rest,
    nothing the fixtures' summaries keep (the failure's parts absent, as in an older record)."""
    unset = dict(track="", samples=STATES, cars=1, mean_l2=0.0, l2_steering=None,
                 l2_speed=None, unsafe_share=0.0, per_class={},
                 detector=DetectorFigures(None, None, None, None),
                 mean_abs_steering_error_deg=None, mean_abs_speed_error_ms=None,
                 mean_speed_ms=None, offroad_events=0, offroad_per_km=None,
                 mean_abs_lateral_m=0.0, distance_m=0.0, longest_stretch_m=0.0, full_laps=0,
                 clean_laps=0, full_lap_share=None, wall_s=0.0)
    return ClosedLoopEvaluation(**{**unset, **figures})


def track_result(samples: int, seed: int, mean_l2: float) -> ClosedLoopEvaluation:
    """One test-track evaluation as summary.json keeps it: the maneuver classes partition
    the ``samples`` states, half of them safe (learning.evaluate.class_statistics)."""
    rng = np.random.default_rng(seed)
    counts = dict(zip(UNSAFE_CLASS_NAMES, rng.multinomial(samples, [1 / 6] * 6).tolist(),
                      strict=True)) | {"safe": samples - samples // 2}
    per_class = {}
    for name in CLASS_NAMES:
        count = counts[name]
        mean = round(float(rng.uniform(0.2, 1.0)), 4) if count else None
        per_class[name] = {"count": count, "mean_l2": mean, "sigma": 0.1 if count else None,
                           "n_within": count // 2,
                           "weakness": (count // 2) / count * mean if count else 0.0}
    return evaluation(mean_l2=mean_l2, unsafe_share=0.5,
                      detector=DetectorFigures(precision=0.6, recall=0.5, auroc=0.7,
                                               flagged_share=0.4),
                      offroad_per_km=0.0, mean_abs_lateral_m=0.1, distance_m=900.0,
                      per_class=per_class)


def make_row(algo: str, iteration: int, rng: np.random.Generator, capped: bool,
             dominant: str, queries: int) -> IterationRow:
    """Row ``iteration`` of a plausible run: row 0 is pi_0's (no labels), rows >= 1 rounds."""
    spent = (max(queries - 5, 0) if capped else queries) if iteration > 0 else 0
    true_counts = rng.multinomial(spent, [0.2, 0.1, 0.2, 0.1, 0.3, 0.05, 0.05])
    if algo == "selective":  # the class its classifier predicted: never safe
        counts = rng.multinomial(spent, [0.0, 0.1, 0.3, 0.1, 0.4, 0.05, 0.05])
    else:  # an algorithm that does not classify counts the true class
        counts = true_counts
    steps = 0 if algo == "bc" or not spent else int(rng.integers(100, 1000))
    weakness = np.round(rng.uniform(0, 1, 6), 3)
    val_l2 = np.round(rng.uniform(0.2, 2.0, 7), 4)
    val_l2[3] = np.nan if iteration == 1 else val_l2[3]
    return IterationRow(
        iteration=iteration, queries=spent,
        queries_by_class=dict(zip(CLASS_NAMES, counts.tolist(), strict=True)),
        queries_true=dict(zip(CLASS_NAMES, true_counts.tolist(), strict=True)),
        weakness=dict(zip(UNSAFE_CLASS_NAMES, weakness.tolist(), strict=True)),
        val_l2={c: None if math.isnan(v) else v
                for c, v in zip(CLASS_NAMES, val_l2.tolist(), strict=True)},
        val_mean_l2=round(float(np.nanmean(val_l2)), 4),
        eval_mean_l2=round(1.5 / (1 + iteration) + rng.uniform(0, 0.1), 4),
        eval_offroad_per_km=round(rng.uniform(0, 2), 3),
        eval_mean_abs_lateral_m=round(rng.uniform(0, 1), 3), eval_distance_m=1000.0,
        val_unsafe_share=round(rng.uniform(0, 0.5), 4),
        detector_precision=round(rng.uniform(0.3, 1), 4),
        detector_recall=round(rng.uniform(0.3, 1), 4),
        detector_auroc=round(rng.uniform(0.5, 1), 4),
        # row 0 is pi_0's: no aggregation round, so no expert calls or hand-overs
        expert_calls=0 if algo == "bc" else int(rng.integers(0, 100)) * (iteration > 0),
        handovers=0 if algo == "bc" else int(rng.integers(0, 20)) * (spent > 0),
        rollout_steps=steps, rollout_offroad_events=0, capped=capped,
        query_unsafe_share=1 - true_counts[0] / spent if spent else None,
        steps_per_query=steps / spent if spent else None,
        dataset_size=D0 + QUERIES * iteration, wall_s=round(rng.uniform(1, 5), 2),
        # the runner logs in row k the dominant classes used in aggregation k, from the
        # weakness of pi_{k-1} (row k-1)
        dominant=dominant if algo == "selective" and iteration > 0 else "",
        allowable="LS;HS" if algo == "selective" and iteration > 0 else "",
        beta=1 - iteration / ITERATIONS if algo == "dagger" and iteration > 0 else None,
        threshold=0.5 if algo in ("selective", "safedagger") and iteration > 0 else None,
        # HG-DAgger's gate: one take-over by its heading rule and one hand-back per iteration i
        takeovers_heading=iteration if algo == "hgdagger" and iteration > 0 else None,
        handbacks=iteration if algo == "hgdagger" and iteration > 0 else None,
    )


def write_run(root: Path, algo: str, seed: int, rng: np.random.Generator,
              last: int = ITERATIONS, queries: int = QUERIES, samples: int = STATES) -> dict:
    """One finished run directory as the runner leaves it (rows 0..last, every algorithm
    bc included, ``samples`` closed-loop states per evaluation), written by the runner's own
    writers; returns what the tests check against: rows as read back, summary, states."""
    run = RunDir.of(root, algo, seed)
    run.path.mkdir(parents=True)
    save_config(fixture_config(algo, last, max(queries, 1), samples), run.config)
    rows, states, previous_top = [], {}, ""
    for iteration in range(last + 1):
        # no queries at all: every round ended on the step cap before its first one
        capped = iteration in CAPPED.get((algo, seed), ()) or (queries == 0 and iteration > 0)
        row = make_row(algo, iteration, rng, capped, previous_top, queries)
        top = sorted(np.argsort(-np.array(list(row.weakness.values())))[:2])
        previous_top = ";".join(UNSAFE_CLASS_NAMES[i] for i in top)
        unsafe = rng.random(samples) < rng.uniform(0.1, 0.6)
        row.eval_unsafe_share = float(unsafe.mean())
        states[iteration] = (rng.uniform(-60, 160, samples), rng.uniform(-20, 200, samples),
                             unsafe)
        if algo in STATE_ALGOS:
            write_states(run, iteration, *states[iteration])
        rows.append(row.rounded())
    records.write_iterations(run.iterations, rows)
    best = min(rows, key=lambda row: (row.val_mean_l2, row.iteration))
    tests = {t: track_result(samples, 7 * seed + k, round(rng.uniform(0.3, 0.6), 4))
             for k, t in enumerate(TRACKS)}
    stress = {t: evaluation(mean_l2=round(rng.uniform(0.5, 2.0), 4), unsafe_share=0.6,
                            offroad_events=int(rng.integers(0, 5)),
                            offroad_per_km=round(rng.uniform(0.0, 4.0), 4),
                            mean_abs_lateral_m=round(rng.uniform(0.1, 1.0), 4),
                            distance_m=800.0, clean_laps=int(rng.integers(0, 4)),
                            full_lap_share=round(rng.uniform(0.0, 1.0), 4))
              for t in STRESS_TRACKS}
    config = fixture_config(algo, last, max(queries, 1), samples)
    picks = choices(rows)  # every rule's pi_i tested, as the runner does (runs.select)
    tested = {i: tests if i == best.iteration else
              {t: track_result(samples, 7 * seed + k + 3 * i, round(rng.uniform(0.3, 0.6), 4))
               for k, t in enumerate(TRACKS)} for i in set(picks.values())}
    summary = records.build_summary(algo, seed, "paper", rows, best, tests, 12.5, stress,
                                    "validation",
                                    {rule: (i, tested[i]) for rule, i in picks.items()})
    records.write_summary(run.summary, summary, rows,
                          records.run_facts(config.to_dict(), "config"), algo, seed)
    run.mark_done()
    assert records.read_iterations(run.iterations) == rows
    return {"rows": rows, "summary": summary, "states": states}


PAPER_ALGOS = [algo for algo in ALGOS if algo not in ("random", "oracle")][:5]
"""The paper's five (a results tree of before the algorithms beyond it)."""


def make_tree(root: Path, algos: tuple[str, ...] = ALGOS) -> dict:
    rng = np.random.default_rng(0)
    return {(a, s): write_run(root, a, s, rng) for a in algos for s in SEEDS}


def drop_fields(path: Path, names: tuple[str, ...]) -> None:
    """Rewrite an iterations file without the columns of the IterationRow fields ``names``,
    as an older runner wrote it."""
    dropped = set()
    for f in dataclasses.fields(IterationRow):
        if f.name in names:
            classes = f.metadata.get("classes")
            dropped |= ({f.metadata["prefix"] + c for c in classes} if classes else {f.name})
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    kept = [c for c in rows[0] if c not in dropped]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=kept, extrasaction="ignore",
                                lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("results") / "smoke"
    truth = make_tree(root)
    return root, truth, write_report(root, progress=False)


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def md_table(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the pipe table of a markdown file, cells stripped."""
    lines = [line for line in path.read_text().splitlines() if line.startswith("|")]
    cells = [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines]
    assert set(lines[1]) <= set("|:- "), "no alignment row under the header"
    return cells[0], cells[2:]


def md_row(path: Path, first: str) -> dict[str, str]:
    """The markdown row whose first cell is ``first``, header -> cell."""
    header, rows = md_table(path)
    return dict(zip(header, next(row for row in rows if row[0] == first), strict=True))


def test_every_table_and_figure_is_written(report):
    root, _, result = report
    expected = [root / "report" / f"{t}{s}" for t in TABLES for s in (".md", ".csv", ".tex")]
    expected += [root / "report" / f"{f}{s}" for f in FIGURES for s in (".png", ".pdf")]
    for path in expected:
        assert path.is_file() and path.stat().st_size > 0, path
    assert set(expected) <= set(result.written)
    assert (root / "report" / "index.md").is_file()
    assert result.missing == [] and result.skipped == [] and result.complete
    assert list(result.runs) == ["selective", "safedagger", "random", "oracle",
                                 "ensembledagger", "dagger", "bc", "hgdagger", "lazydagger",
                                 "thriftydagger", "bc_x5", "dagger_x5"]
    gates = {(r["algo"], r["column"]): r for r in read_csv(root / "report" / "gates_table.csv")}
    assert sorted(gates) == [("hgdagger", "handbacks"), ("hgdagger", "takeovers_heading")]
    mean_round = sum(range(1, ITERATIONS + 1)) / ITERATIONS  # round i holds i
    assert gates["hgdagger", "takeovers_heading"]["per_round"] == f"{mean_round:.3f}"
    assert (gates["hgdagger", "handbacks"]["first_round"],
            gates["hgdagger", "handbacks"]["last_round"]) == ("1.000", f"{ITERATIONS:.3f}")
    assert not list((root / "report").glob(".*")), "temporary files left behind"
    assert (root / "report" / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (root / "report" / "per_class_l2.pdf").read_bytes()[:5] == b"%PDF-"


def test_query_table_totals_and_paper_values(report):
    root, truth, _ = report
    rows = {row["iteration"]: row for row in read_csv(root / "report" / "query_table.csv")}
    for name in UNSAFE_CLASS_NAMES:
        total = np.mean([sum(r.queries_by_class[name] for r in truth["selective", s]["rows"])
                         for s in SEEDS])
        assert float(rows["total"][f"selective_{name}"]) == pytest.approx(total)
    assert float(rows["total"]["selective_all"]) == QUERIES * ITERATIONS
    assert float(rows["total"]["safedagger"]) == QUERIES * ITERATIONS
    first = np.mean([truth["selective", s]["rows"][1].queries_by_class["HR"] for s in SEEDS])
    assert float(rows["1"]["selective_HR"]) == pytest.approx(first)
    assert rows["total"]["paper_selective_all"] == "3200"
    assert rows["total"]["paper_safedagger"] == "3200"
    assert rows["1"]["paper_selective_HL"] == "127" and rows["10"]["paper_selective_HL"] == "205"
    assert rows["4"]["selective_HL"] == ""  # our runs stop at 3, the paper's go on to 10
    total = md_row(root / "report" / "query_table.md", "Total")
    assert total["paper Selective all"] == "3200"
    assert total["Selective all"] == str(QUERIES * ITERATIONS)
    tex = (root / "report" / "query_table.tex").read_text()
    assert "\\hline\\hline" in tex and "\\begin{tabular}" in tex and "3200" in tex
    assert "\\hline\nTotal & " in tex  # a rule above the totals


def test_weakness_table_marks_dominant_classes(report):
    root, truth, _ = report
    rows = read_csv(root / "report" / "weakness_table.csv")
    first = rows[0]
    assert first["iteration"] == "1" and first["policy_iteration"] == "0"
    mean_ll = np.mean([truth["selective", s]["rows"][0].weakness["LL"] for s in SEEDS])
    assert first["LL"] == f"{mean_ll:.3f}"
    assert first["paper_HL"] == "0.321" and first["paper_dominant"] == "HL;HR"
    assert len(first["dominant"].split(";")) == 2
    for row in rows:  # row k: what the runs logged in their row k, used in aggregation k
        k = int(row["iteration"])
        logged = [truth["selective", s]["rows"][k].dominant for s in SEEDS
                  if k < len(truth["selective", s]["rows"])]
        assert row["dominant_logged"] == " | ".join(logged), k
    path = root / "report" / "weakness_table.md"
    paper_row = md_row(path, "1")
    assert paper_row["paper HL"] == "**0.321**" and paper_row["paper HR"] == "**0.694**"
    assert paper_row["paper LL"] == "0.004"
    ours_bold = [sum(cell.startswith("**") for cell in row) for row in md_table(path)[1]]
    assert ours_bold[: ITERATIONS + 1] == [4] * (ITERATIONS + 1)  # two ours, two paper's
    tex = (root / "report" / "weakness_table.tex").read_text()
    assert "\\textbf{0.321}" in tex and "$\\pi_{0}$" in tex


def test_test_tracks_table_has_ci_and_paper_values(report):
    root, truth, _ = report
    markdown = (root / "report" / "test_tracks_table.md").read_text()
    assert "0.4794" in markdown and "0.5518" in markdown and "0.3254" in markdown
    rows = {row["track"]: row for row in read_csv(root / "report" / "test_tracks_table.csv")}
    values = [truth["selective", s]["summary"]["test_mean_l2"]["test1"] for s in SEEDS]
    half = 12.706204736 * np.std(values, ddof=1) / math.sqrt(2)
    assert rows["test1"]["selective_mean"] == f"{np.mean(values):.4f}"
    assert rows["test1"]["selective_ci95"] == f"{half:.4f}"
    assert rows["test1"]["selective_n"] == "2"
    assert rows["test1"]["paper_selective"] == "0.4794"
    assert f"{np.mean(values):.4f} ± {half:.4f}" in markdown
    assert "$\\pm$" in (root / "report" / "test_tracks_table.tex").read_text()
    summary = {row["algo"]: row for row in read_csv(root / "report" / "summary_table.csv")}
    for algo in ("selective", "dagger", "bc"):  # bc's expert-driven samples are labels too
        assert summary[algo]["queries_total"] == str(QUERIES * ITERATIONS), algo


def test_mean_ci_matches_scipy_t_interval():
    values = [1.0, 2.0, 3.0, 4.0, 5.0, float("nan"), float("inf")]
    mean, half, n = mean_ci(values)
    assert (mean, n) == (3.0, 5)
    low, high = stats.t.interval(0.95, 4, loc=3.0, scale=stats.sem([1, 2, 3, 4, 5]))
    assert half == pytest.approx((high - low) / 2, rel=1e-12)
    assert half == pytest.approx(2.776445105 * math.sqrt(2.5) / math.sqrt(5), rel=1e-9)
    sample = np.random.default_rng(4).normal(0.5, 0.2, 30)
    mean, half, n = mean_ci(sample.tolist(), confidence=0.9)
    low, high = stats.t.interval(0.9, 29, loc=sample.mean(), scale=stats.sem(sample))
    assert n == 30 and mean == pytest.approx(sample.mean(), rel=1e-12)
    assert half == pytest.approx((high - low) / 2, rel=1e-12)
    _, half, _ = mean_ci([0.3, 0.5])  # df 1: t = 12.706
    assert half == pytest.approx(12.706204736 * 0.1, rel=1e-9)
    mean, half, n = mean_ci([0.7, float("nan")])
    assert mean == 0.7 and math.isnan(half) and n == 1
    mean, half, n = mean_ci([])
    assert math.isnan(mean) and math.isnan(half) and n == 0


def test_rerun_gives_byte_identical_tables(report, tmp_path):
    """A tables-only report, then a full one over it: the tables and index of a first report."""
    root, _, _ = report
    copy = tmp_path / "elsewhere"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("report"))
    write_report(copy, progress=False, tables_only=True)
    write_report(copy, progress=False)
    for name in TABLES:
        for suffix in (".md", ".csv", ".tex"):
            first = (root / "report" / f"{name}{suffix}").read_bytes()
            assert first == (copy / "report" / f"{name}{suffix}").read_bytes(), name + suffix
    assert (root / "report/index.md").read_bytes() == (copy / "report/index.md").read_bytes()


def test_partial_results_report_the_rest_and_name_what_is_missing(tmp_path):
    root = tmp_path / "partial"
    make_tree(root)
    RunDir.of(root, "dagger", 1).done.unlink()
    RunDir.of(root, "bc", 0).summary.unlink()
    shutil.rmtree(RunDir.of(root, "ensembledagger", 1).path)
    (root / "_cache").mkdir()
    result = write_report(root, progress=False, tables_only=True)
    assert result.missing == [
        "dagger/seed_1 (no DONE: unfinished run)",
        "bc/seed_0 (no summary.json)",
    ]
    assert result.not_run == ["ensembledagger/seed_1 (not run)"]  # fewer seeds: a note
    assert not result.complete and "dagger/seed_1" in result.missing_line()
    assert result.runs["dagger"] == [0] and result.runs["bc"] == [1]
    summary = {row["algo"]: row for row in read_csv(root / "report" / "summary_table.csv")}
    assert summary["dagger"]["seeds"] == "0" and summary["selective"]["seeds"] == "0;1"
    index = (root / "report" / "index.md").read_text()
    assert "dagger/seed_1 (no DONE" in index and "ensembledagger/seed_1 (not run)" in index


def test_the_selection_table_is_each_seeds_pick_under_each_rule(report):
    """Each CSV row is its run's summary: the pi_i the rule chose and its test-track l2, the
    mean of the summary's per-track l2 of that pi_i; each algorithm's mean row (md) is the
    mean over its seeds, and the tex names pi_i as LaTeX does."""
    root, truth, _ = report
    rows = read_csv(root / "report" / "selection_table.csv")
    assert sorted((r["algo"], int(r["seed"]), r["rule"]) for r in rows) == sorted(
        (a, s, rule) for a, s in truth for rule in ("validation", "closed_loop", "last"))
    for row in rows:
        entry = truth[row["algo"], int(row["seed"])]["summary"]["selections"][row["rule"]]
        assert int(row["iteration"]) == entry["iteration"]
        assert float(row["test_l2"]) == pytest.approx(
            np.mean(list(entry["test_mean_l2"].values())), abs=5e-5)
    header, shown = md_table(root / "report" / "selection_table.md")
    for algo, title in titles().items():
        l2 = [np.mean(list(truth[algo, s]["summary"]["selections"]["last"]["test_mean_l2"]
                           .values())) for s in SEEDS]
        mean_row = next(r for r in shown if r[0] == title and r[1].startswith("mean"))
        assert mean_row[1] == f"mean (n={len(SEEDS)})"
        assert mean_row[header.index("last")] == (
            f"{np.mean(l2):.3f} ± {mean_ci(l2)[1]:.3f}")
    assert "$\\pi_{" in (root / "report" / "selection_table.tex").read_text()


def test_tables_needing_an_absent_algorithm_are_skipped(tmp_path):
    root = tmp_path / "noselective"
    make_tree(root, ("selective", "safedagger", "dagger", "bc"))
    write_report(root, progress=False, tables_only=True)
    shutil.rmtree(root / "selective")
    result = write_report(root, progress=False)
    assert [item.split(" ")[0] for item in result.skipped] == [
        "query_table", "weakness_table", "paired_table", "beyond_table", "gates_table",
        "per_class_l2"]
    claims = [row["claim"] for row in read_csv(root / "report" / "claims_table.csv")]
    assert claims[0].startswith("DAgger beats BC")  # DAgger and BC ran: the premise is read
    assert not any("Selective" in claim for claim in claims)
    assert result.missing == []
    assert not (root / "report" / "query_table.md").exists(), "stale table left behind"
    assert (root / "report" / "test_tracks_table.md").is_file()
    assert (root / "report" / "iterations_table.md").is_file()
    assert "Selective SafeDAgger" not in read_csv(root / "report" / "summary_table.csv")[0]
    assert "selective" not in {row["algo"] for row in
                               read_csv(root / "report" / "iterations_table.csv")}


def test_tables_only_rewrites_every_table_and_leaves_every_figure_as_it_was(report, tmp_path,
                                                                          monkeypatch, capsys):
    """`sdagger report --tables-only`: the tables are those of a full report, byte for byte;
    no figure is drawn, each figure's files keep their bytes (a missing one stays missing), and
    the index names them under "Not redrawn"."""
    from conftest import call_main

    root, _, _ = report
    copy = tmp_path / "smoke"
    shutil.copytree(root, copy)
    kept = copy / "report" / f"{FIGURES[0]}.png"
    kept.write_bytes(b"an older figure")
    (copy / "report" / f"{FIGURES[1]}.pdf").unlink()
    for name in TABLES:
        (copy / "report" / f"{name}.md").write_text("stale")
    code, out, err = call_main(monkeypatch, capsys, "report", str(copy), "--tables-only")
    assert code == 0, err
    assert f"not redrawn (--tables-only): {', '.join(FIGURES)}" in out
    for name in TABLES:
        for suffix in (".md", ".csv", ".tex"):
            path = f"report/{name}{suffix}"
            assert (copy / path).read_bytes() == (root / path).read_bytes(), path
    assert kept.read_bytes() == b"an older figure"
    assert not (copy / "report" / f"{FIGURES[1]}.pdf").exists()
    for name in FIGURES[2:]:
        path = f"report/{name}.png"
        assert (copy / path).read_bytes() == (root / path).read_bytes(), path
    index = (copy / "report" / "index.md").read_text()
    listed = index.split("## Not redrawn (tables only)\n\n")[1].split("\n\n")[0]
    assert listed.splitlines() == [f"- {name}" for name in FIGURES]


def test_missing_or_empty_results_dir_is_a_user_error(tmp_path):
    with pytest.raises(UserInputError, match="does not exist"):
        write_report(tmp_path / "nowhere", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserInputError, match="no runs"):
        write_report(tmp_path / "empty", progress=False)
    RunDir.of(tmp_path / "unfinished", "selective", 0).path.mkdir(parents=True)
    with pytest.raises(UserInputError, match="no complete runs"):
        write_report(tmp_path / "unfinished", progress=False)


@pytest.mark.parametrize(
    ("which", "text", "fragment"),
    [
        ("iterations", "iteration,queries\n0,0\n1,abc\n", "not a number"),
        ("iterations", "iteration,eval_mean_l2\n0,0.5\n", "no column queries"),
        ("iterations", "iteration,queries\n0,0\n0,5\n", "appears twice"),
        ("iterations", "iteration,queries\n0,0,7\n", "wrong number of fields"),
        ("iterations", "", "empty CSV"),
        ("summary", "{not json", "not valid JSON"),
        ("summary", '{"test_mean_l2": [1, 2]}', "test_mean_l2"),
    ],
)
def test_corrupt_files_are_user_errors_naming_the_file(tmp_path, which, text, fragment):
    root = tmp_path / "corrupt"
    make_tree(root)
    bad = getattr(RunDir.of(root, "safedagger", 1), which)
    bad.write_text(text)
    with pytest.raises(UserInputError, match=fragment) as caught:
        write_report(root, progress=False)
    assert str(bad) in str(caught.value)
    assert "\n" not in str(caught.value)
    assert not (root / "report").exists()


def test_paper_values_match_the_published_tables():
    assert paper_values.QUERY_SELECTIVE[1] == {
        "LL": 0, "HL": 127, "LR": 38, "HR": 155, "LS": 0, "HS": 0}
    assert sum(sum(row.values()) for row in paper_values.QUERY_SELECTIVE.values()) == 3207
    assert sum(paper_values.QUERY_SAFEDAGGER.values()) == paper_values.QUERY_TOTAL_SAFEDAGGER
    for iteration, row in paper_values.WEAKNESS.items():
        top = sorted(row, key=row.get, reverse=True)[:2]
        assert set(top) == set(paper_values.WEAKNESS_DOMINANT[iteration]), iteration
    assert paper_values.TEST_TRACKS["test1"] == {"selective": 0.4794, "safedagger": 0.5518}


def test_weakness_table_shows_the_dominant_classes_each_aggregation_used(tmp_path):
    root = tmp_path / "dominant"
    write_run(root, "selective", 0, np.random.default_rng(1))
    path = RunDir.of(root, "selective", 0).iterations
    rows = records.read_iterations(path)
    tops = (("HR", "HL"), ("LL", "HR"), ("LL", "HL"), ("LS", "HS"))  # pi_0..pi_3's weakest
    for row, top in zip(rows, tops, strict=True):
        row.weakness = dict.fromkeys(UNSAFE_CLASS_NAMES, 0.1) | {top[0]: 0.9, top[1]: 0.8}
    for row, logged in zip(rows, ("", "HL;HR", "LL;HR", "LL;HL"), strict=True):
        row.dominant = logged  # row k logs the classes aggregation k used: pi_{k-1}'s
    records.write_iterations(path, rows)
    runs, _ = discover_runs(root)
    table = {row["iteration"]: row for row in csv.DictReader(weakness_table(runs).csv()
                                                                .splitlines())}
    assert [table[k]["dominant"] for k in "1234"] == ["HR;HL", "LL;HR", "LL;HL", "LS;HS"]
    assert [table[k]["dominant_logged"] for k in "1234"] == ["HL;HR", "LL;HR", "LL;HL", ""]
    assert [table[k]["policy_iteration"] for k in "1234"] == ["0", "1", "2", "3"]
    assert {table[str(k)]["dominant_logged"] for k in range(5, 11)} == {""}


def _fmt(value: float, digits: int) -> str:
    return f"{value:.{digits}f}"


def test_summary_table_counts_capped_iterations_and_what_the_queries_bought(report):
    root, truth, result = report
    summary = {row["algo"]: row for row in read_csv(root / "report" / "summary_table.csv")}
    for algo in ALGOS:
        runs = [truth[algo, s]["rows"] for s in SEEDS]
        queries = [sum(r.queries for r in rows[1:]) for rows in runs]
        truly_safe = [sum(r.queries_true["safe"] for r in rows[1:]) for rows in runs]
        steps = [sum(r.rollout_steps for r in rows[1:]) for rows in runs]
        row = summary[algo]
        assert row["query_unsafe_share"] == _fmt(
            np.mean([1 - s / q for s, q in zip(truly_safe, queries, strict=True)]), 3)
        assert row["steps_per_query"] == _fmt(
            np.mean([s / q for s, q in zip(steps, queries, strict=True)]), 1)
        assert row["rollout_steps_total"] == f"{np.mean(steps):g}"
        assert row["dataset_size_final"] == str(D0 + QUERIES * ITERATIONS)
        assert row["detector_auroc_mean"] == _fmt(np.mean(
            [np.mean([r.detector_auroc for r in rows[:ITERATIONS]]) for rows in runs]), 3)
        assert row["pi0_val_unsafe_share"] == _fmt(
            np.mean([rows[0].val_unsafe_share for rows in runs]), 3)
        assert row["pi0_eval_unsafe_share"] == _fmt(
            np.mean([rows[0].eval_unsafe_share for rows in runs]), 3)
        assert row["n"] == str(len(SEEDS))
        capped = algo == "ensembledagger"
        assert (row["capped_count"], row["capped_iterations"]) == (
            ("1", "s1:1;3") if capped else ("0", ""))  # seeds 0 and 1 capped 0 and 2 times
    assert summary["bc"]["rollout_steps_total"] == "0"  # the expert drives bc's samples
    assert summary["bc"]["steps_per_query"] == "0.0"
    warning = ("WARNING: ensembledagger seed 1 ended iterations 1, 3 on the step cap "
               "(loop.max_rollout_steps); its budget was not spent")
    assert result.warnings == [warning]
    assert f"- {warning}" in (root / "report" / "index.md").read_text()
    path = root / "report" / "summary_table.md"
    assert warning in path.read_text()
    ensemble = md_row(path, "EnsembleDAgger")
    assert (ensemble["capped"], ensemble["capped iterations"]) == ("**1**", "**s1:1;3**")
    assert md_row(path, "DAgger")["capped"] == "0"
    assert ensemble["rollout steps"] == summary["ensembledagger"]["rollout_steps_total"]
    assert ensemble["final dataset size"] == str(D0 + QUERIES * ITERATIONS)
    assert "WARNING: ensembledagger seed 1" in (root / "report" / "summary_table.tex").read_text()


def test_iterations_table_shows_true_classes_rollout_steps_dataset_beta_threshold(report):
    root, truth, _ = report
    table = {(row["algo"], int(row["iteration"])): row
             for row in read_csv(root / "report" / "iterations_table.csv")}
    assert sorted(table) == sorted((a, i) for a in ALGOS for i in range(ITERATIONS + 1))
    for (algo, iteration), row in table.items():
        ours = [truth[algo, s]["rows"][iteration] for s in SEEDS]
        for name in CLASS_NAMES:
            true = np.mean([r.queries_true[name] for r in ours])
            assert row[f"queries_true_{name}"] == f"{true:g}", (algo, iteration, name)
        assert row["queries"] == f"{np.mean([r.queries for r in ours]):g}"
        assert row["rollout_steps"] == f"{np.mean([r.rollout_steps for r in ours]):g}"
        assert row["dataset_size"] == str(D0 + QUERIES * iteration)
        beta = ours[0].beta
        assert row["beta"] == ("" if beta is None else _fmt(beta, 3)), (algo, iteration)
        threshold = ours[0].threshold
        assert row["threshold"] == ("" if threshold is None else _fmt(threshold, 3))
        capped = sum(iteration in CAPPED.get((algo, s), ()) for s in SEEDS)
        assert row["capped_seeds"] == str(capped)
    assert table["dagger", 1]["beta"] == "0.667" and table["dagger", 0]["beta"] == ""
    assert table["selective", 2]["threshold"] == "0.500"
    assert table["bc", 1]["rollout_steps"] == "0" and table["bc", 1]["queries"] == "32"
    assert table["ensembledagger", 1]["queries"] == f"{QUERIES - 2.5:.1f}"  # seed 1 capped
    path = root / "report" / "iterations_table.md"
    header, rows = md_table(path)
    assert header[:4] == ["Algorithm", "Iter.", "queries", "true safe"]
    assert {"rollout steps", "dataset size", "β", "threshold", "capped"} <= set(header)
    assert [row[0] for row in rows if row[0]] == [
        "Selective SafeDAgger", "SafeDAgger", "Random gate", "Oracle gate (not deployable)",
        "EnsembleDAgger", "DAgger", "BC", "HG-DAgger", "LazyDAgger", "ThriftyDAgger", "BC ×5",
        "DAgger ×5"]
    ensemble = next(i for i, row in enumerate(rows) if row[0] == "EnsembleDAgger")
    cells = dict(zip(header, rows[ensemble + 1], strict=True))
    assert (cells["Iter."], cells["capped"]) == ("1", "**1**")
    assert cells["true safe"] == table["ensembledagger", 1]["queries_true_safe"]
    tex = (root / "report" / "iterations_table.tex").read_text()
    assert "$\\beta$" in tex and "true safe" in tex and "\\hline\nSafeDAgger & 0 &" in tex


def _bar_panels(fig) -> dict[str, list[list[float]]]:
    """Title -> per class (in CLASS_NAMES order) the bar heights of each stacked-bar panel."""
    panels = {}
    for ax in fig.axes:
        assert [c.get_label() for c in ax.containers] == list(CLASS_NAMES)
        panels[ax.get_title()] = [[p.get_height() for p in c] for c in ax.containers]
    return panels


def _expected_bars(truth, algo: str, prefix: str) -> list[list[float]]:
    return [[float(np.mean([truth[algo, s]["rows"][i].value(f"{prefix}{c}") for s in SEEDS]))
             for i in range(1, ITERATIONS + 1)] for c in CLASS_NAMES]


def _total(truth, algo: str) -> str:
    return f"{np.mean([truth[algo, s]['summary']['queries_total'] for s in SEEDS]):g}"


def test_queries_per_class_shows_selective_by_predicted_and_by_true_class(report):
    root, truth, _ = report
    panels = _bar_panels(queries_per_class_figure(discover_runs(root)[0]))
    predicted = "by predicted class (what triggered the query)"
    expected = {
        f"Selective SafeDAgger: {_total(truth, 'selective')} queries, {predicted}":
            _expected_bars(truth, "selective", "queries_"),
        f"Selective SafeDAgger: {_total(truth, 'selective')} queries, by true class":
            _expected_bars(truth, "selective", "queries_true_"),
        **{f"{name}: {_total(truth, algo)} queries, by true class":
           _expected_bars(truth, algo, "queries_true_")
           for algo, name in titles().items() if algo != "selective"},
    }
    assert panels == expected
    assert expected[f"Selective SafeDAgger: 96 queries, {predicted}"] != expected[
        "Selective SafeDAgger: 96 queries, by true class"]


def test_an_algorithm_without_queries_gets_no_panel(tmp_path):
    root = tmp_path / "silent"
    rng = np.random.default_rng(5)
    write_run(root, "selective", 0, rng)
    write_run(root, "dagger", 0, rng, queries=0)
    panels = _bar_panels(queries_per_class_figure(discover_runs(root)[0]))
    assert [title.split(":")[0] for title in panels] == ["Selective SafeDAgger"] * 2


def test_unsafe_map_plots_exactly_the_unsafe_states(tmp_path):
    root = tmp_path / "maps"
    rng = np.random.default_rng(2)
    truth = {(a, s): write_run(root, a, s, rng, last=4, samples=4 if a == "selective" else
                               STATES) for a in ("selective", "bc") for s in SEEDS}
    selective = RunDir.of(root, "selective", 0)
    write_states(selective, 1, [0, 10, 20, 30], [0, 0, 5, 5], [True, False, True, False])
    write_states(selective, 4, [1, 2, 3, 5], [9, 8, 7, 5], [False] * 3 + [True])
    selective.eval_states(2).unlink()  # pi_2, N//2: no panel
    result = write_report(root, progress=False)
    for suffix in (".png", ".pdf"):
        assert root / "report" / f"unsafe_map{suffix}" in result.written
        assert (root / "report" / f"unsafe_map{suffix}").is_file()
    fig = unsafe_map_figure(discover_runs(root)[0])
    expected = [  # (title, safe states, unsafe states): the first seed of each algorithm
        ("$\\pi_{1}$: 50.0% unsafe", [[10, 0], [30, 5]], [[0, 0], [20, 5]]),
        ("$\\pi_{4}$: 25.0% unsafe", [[1, 9], [2, 8], [3, 7]], [[5, 5]]),
    ]
    for iteration in (1, 2, 4):  # bc: pi_1, pi_{N//2} and pi_N
        x, y, unsafe = truth["bc", 0]["states"][iteration]
        positions = np.column_stack([x, y]).astype(np.float32)
        expected.append((f"$\\pi_{{{iteration}}}$: {100 * unsafe.mean():.1f}% unsafe",
                         positions[~unsafe], positions[unsafe]))
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == [title for title, _, _ in expected]
    for ax, (title, safe, unsafe) in zip(panels, expected, strict=True):
        colors = {to_hex(c.get_facecolor()[0]): np.asarray(c.get_offsets())
                  for c in ax.collections}
        assert set(colors) == {SAFE_STATE_COLOR, UNSAFE_STATE_COLOR}, title
        assert np.array_equal(colors[UNSAFE_STATE_COLOR], np.asarray(unsafe, np.float64))
        assert np.array_equal(colors[SAFE_STATE_COLOR], np.asarray(safe, np.float64))
    assert "first seed only" in fig.get_suptitle()
    assert "seed 0, first of 2" in fig.axes[0].get_ylabel()


def test_a_corrupt_eval_states_file_is_a_user_error_naming_it(tmp_path):
    root = tmp_path / "corrupt_states"
    write_run(root, "selective", 0, np.random.default_rng(3))
    bad = RunDir.of(root, "selective", 0).eval_states(1)
    bad.write_bytes(b"not a zip")
    with pytest.raises(UserInputError, match="not a readable eval_states.npz") as caught:
        unsafe_map_figure(discover_runs(root)[0])
    assert str(bad) in str(caught.value) and "\n" not in str(caught.value)


def test_runs_without_the_new_columns_or_states_still_report(tmp_path):
    root = tmp_path / "legacy"
    truth = make_tree(root, PAPER_ALGOS)
    for algo, seed in truth:
        run = RunDir.of(root, algo, seed)
        drop_fields(run.iterations, NEW_FIELDS)
        summary = json.loads(run.summary.read_text())
        del summary["stress"]  # written before the stress suite, by a config without it
        del summary["select"], summary["selections"]  # and before protocol 3's rules
        run.summary.write_text(json.dumps(summary))
        config = yaml.safe_load(run.config.read_text())
        del config["loop"]["stress_tracks"]
        run.config.write_text(yaml.safe_dump(config))
        for iteration in range(ITERATIONS + 1):
            run.eval_states(iteration).unlink(missing_ok=True)
    result = write_report(root, progress=False)
    assert [item.split(" ")[0] for item in result.skipped] == [
        "beyond_table", "selection_table", "gates_table", "detector_auroc", "unsafe_map",
        "stress_table", "stress"]
    assert result.missing == [] and result.warnings == []
    new = ("rollout_steps_total", "capped_count", "capped_iterations", "query_unsafe_share",
           "steps_per_query", "detector_auroc_mean", "pi0_val_unsafe_share",
           "pi0_eval_unsafe_share", "dataset_size_final")
    for row in read_csv(root / "report" / "summary_table.csv"):
        assert [row[c] for c in new] == [""] * len(new), row["algo"]
    for row in read_csv(root / "report" / "iterations_table.csv"):
        assert row["queries_true_safe"] == row["dataset_size"] == row["capped_seeds"] == ""
        assert row["queries"] != ""
    panels = _bar_panels(queries_per_class_figure(discover_runs(root)[0]))
    # no true classes logged: selective by its predicted class only, the others from queries_*
    assert list(panels) == [
        "Selective SafeDAgger: 96 queries, by predicted class (what triggered the query)",
        "SafeDAgger: 96 queries, by true class",
        f"EnsembleDAgger: {_total(truth, 'ensembledagger')} queries, by true class",
        "DAgger: 96 queries, by true class",
        "BC: 96 queries, by true class"]
    assert panels["DAgger: 96 queries, by true class"] == _expected_bars(truth, "dagger",
                                                                         "queries_")


REPORT_DIR = Path(sdagger_cli.report.__file__).parent
THIRD_PARTY = ("numpy", "pandas", "scipy", "matplotlib", "tqdm")
"""What report/ may import besides the standard library and the package (whose own imports
tests/test_layers.py checks)."""


def test_report_imports_only_plotting_and_tables_libraries():
    for path in sorted(REPORT_DIR.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for top in (name.split(".")[0] for name in names):
                ok = (top in sys.stdlib_module_names or top in ("__future__", "sdagger_cli")
                      or top in THIRD_PARTY)
                assert ok, f"{path.name} imports {top}"


def test_report_leaves_the_layout_to_rundir():
    """File and folder names are runs.rundir's: no string in report/ spells one."""
    for path in sorted(REPORT_DIR.glob("*.py")):
        strings = [node.value for node in ast.walk(ast.parse(path.read_text()))
                   if isinstance(node, ast.Constant) and isinstance(node.value, str)]
        for name in ("iterations.csv", "summary.json", "DONE", "seed_", "eval_states.npz"):
            assert not any(name in text for text in strings), f"{path.name} spells {name!r}"


def test_stress_table_gives_each_track_and_all_of_them_over_seeds(report):
    """Per stress track the mean over seeds of each run's figure; 'all' the mean over seeds of
    each run's mean over the tracks; one seed gives the mean alone."""
    root, truth, _ = report
    rows = {(row["track"], row["algo"]): row
            for row in read_csv(root / "report" / "stress_table.csv")}
    assert {track for track, _ in rows} == {*STRESS_TRACKS, "all"}
    for algo in ALGOS:
        seeds = [s for a, s in truth if a == algo]
        for key in ("mean_l2", "offroad_per_km", "mean_abs_lateral_m", "full_lap_share"):
            for track in STRESS_TRACKS:
                values = [truth[(algo, s)]["summary"]["stress"][track][key] for s in seeds]
                assert float(rows[(track, algo)][f"{key}_mean"]) == pytest.approx(
                    np.mean(values), abs=1e-3)
                assert rows[(track, algo)][f"{key}_n"] == str(len(seeds))
            per_seed = [np.mean([truth[(algo, s)]["summary"]["stress"][t][key]
                                 for t in STRESS_TRACKS]) for s in seeds]
            assert float(rows[("all", algo)][f"{key}_mean"]) == pytest.approx(
                np.mean(per_seed), abs=1e-3)
            half = rows[("all", algo)][f"{key}_ci95"]
            assert (half == "") == (len(seeds) == 1)
    header, _ = md_table(root / "report" / "stress_table.md")
    assert header == ["Track", "Algorithm", "mean l2", "off-road / km", "abs lateral (m)",
                      "full laps", "n"]


def test_the_report_names_and_orders_algorithms_by_the_registry():
    """No written-out list: a newly registered algorithm takes its title and rank at once, and
    an unregistered name (a tree from another checkout) comes last, A-Z, as it is."""
    from sdagger_cli import algorithms
    from sdagger_cli.algorithms.base import Algorithm
    from sdagger_cli.report.names import algo_order, display_name

    assert algo_order(["zzz", "bc", "thriftydagger", "selective", "aaa"]) == [
        "selective", "bc", "thriftydagger", "aaa", "zzz"]
    assert [display_name(a) for a in ("hgdagger", "lazydagger", "mystery")] == [
        "HG-DAgger", "LazyDAgger", "mystery"]

    @algorithms.register("test_first", title="First Of All", rank=1)
    class First(Algorithm):
        pass

    try:
        assert algo_order(["bc", "test_first"]) == ["test_first", "bc"]
        assert display_name("test_first") == "First Of All"
    finally:
        algorithms._REGISTRY.pop("test_first", None)


def _run_with_tests(algo: str, seed: int, l2: dict[str, float]):
    """A report Run whose summary holds only ``test_mean_l2`` (what the paired table reads)."""
    from sdagger_cli.report.read import Run

    return Run(RunDir.of(Path("/nowhere"), algo, seed), [IterationRow(iteration=0)],
               {"test_mean_l2": l2})


def test_paired_differences_pair_seeds_and_use_scipys_tests():
    """Differences are per seed, over the seeds both finished (seed 3 of the other is not
    Selective's, seed 4 has no test2), in any order; the interval and the two tests are
    scipy's on those differences."""
    from scipy import stats as scipy_stats

    from sdagger_cli.report.paired import paired

    selective = [_run_with_tests("selective", s, {"test1": v, "test2": 0.5})
                 for s, v in ((2, 0.30), (0, 0.40), (1, 0.35), (4, 0.33))]
    other = [_run_with_tests("safedagger", s, {"test1": v, **({"test2": 0.6} if s != 4 else {})})
             for s, v in ((0, 0.50), (1, 0.47), (3, 0.10), (2, 0.38), (4, 0.45))]
    result = paired(selective, other, "test1")
    expected = np.array([0.40 - 0.50, 0.35 - 0.47, 0.30 - 0.38, 0.33 - 0.45])  # seeds 0, 1, 2, 4
    np.testing.assert_allclose(result.differences, expected)
    assert result.n == 4 and result.mean == pytest.approx(expected.mean())
    low, high = scipy_stats.t.interval(0.95, 3, loc=expected.mean(),
                                       scale=scipy_stats.sem(expected))
    assert result.half_width == pytest.approx((high - low) / 2)
    assert result.t_p == pytest.approx(scipy_stats.ttest_rel([0.40, 0.35, 0.30, 0.33],
                                                             [0.50, 0.47, 0.38, 0.45]).pvalue)
    assert result.wilcoxon_p == pytest.approx(scipy_stats.wilcoxon(expected).pvalue)
    assert result.verdict(result.t_p) == "Selective lower"
    assert result.verdict(0.05) == "inconclusive at 4 seeds"  # the family's correction binds
    assert paired(selective, other, "test2").n == 3  # seed 4 has no test2


@pytest.mark.parametrize("differences, verdict", [
    ((-0.1,), "inconclusive at 1 seed"),
    ((-0.3, 0.2, -0.1), "inconclusive at 3 seeds"),
    ((0.2, 0.25, 0.3), "Selective higher"),
    ((-0.2, -0.25, -0.3), "Selective lower"),
])
def test_a_difference_is_called_only_when_its_interval_excludes_zero(differences, verdict):
    from sdagger_cli.report.paired import paired

    selective = [_run_with_tests("selective", s, {"test1": 1.0 + d})
                 for s, d in enumerate(differences)]
    other = [_run_with_tests("dagger", s, {"test1": 1.0}) for s in range(len(differences))]
    result = paired(selective, other, "test1")
    assert result.verdict(result.t_p) == verdict  # a family of one: Holm's p is the t-test's


def _paired_study(rng, shift: float, seeds: int = 6) -> tuple[list[str], list[str]]:
    """One simulated study's paired table, Selective against six others on three tracks (a
    shared per-seed effect plus independent noise per algorithm; ``shift`` moves DAgger's l2
    on every track): its verdicts, and those of reading each unadjusted interval."""
    from sdagger_cli.report.paired import family_verdicts, paired_values

    base = rng.normal(0.5, 0.1, size=(seeds, 3))
    l2 = {algo: base + rng.normal(0, 0.05, size=base.shape) + (shift if algo == "dagger" else 0)
          for algo in ("selective", "safedagger", "ensembledagger", "dagger", "bc",
                       "hgdagger", "lazydagger")}
    results = [paired_values(dict(enumerate(l2["selective"][:, k])), dict(enumerate(v[:, k])))
               for k in range(3) for algo, v in l2.items() if algo != "selective"]
    return ([verdict for _, verdict in family_verdicts(results)],
            [result.verdict(result.t_p) for result in results])


def test_the_paired_table_is_calibrated_as_one_family():
    """Null: all seven alike. Over 200 studies of 18 comparisons, fewer than 10% give any
    verdict under Holm (it holds the family-wise rate at 5%), where reading each unadjusted
    interval gives one in more than a quarter; a true shift of 0.3 on every track is found in
    every study."""
    rng = np.random.default_rng(7)
    studies = [_paired_study(rng, 0.0) for _ in range(200)]
    called = [sum(any(not v.startswith("inconclusive") for v in s[k]) for s in studies)
              for k in (0, 1)]
    assert called[0] < 20 and called[1] > 50
    dagger = [k for k in range(18) if k % 6 == 2]  # the rows of the shifted algorithm
    for _ in range(20):
        verdicts = _paired_study(rng, 0.3)[0]
        assert [verdicts[k] for k in dagger] == ["Selective lower"] * 3


def test_the_beyond_table_pairs_each_new_algorithm_with_each_paper_variant_as_one_family():
    """Per seed the test-track l2 averaged over the tracks, the new algorithm minus the
    paper's; every (new, variant) pair is a row, BC none, and Holm's correction runs over all
    rows: a shift of -0.2 over 6 seeds is found, no shift is not."""
    from scipy import stats as scipy_stats

    from sdagger_cli.report.paired import beyond_table, has_beyond

    noise = np.random.default_rng(3).normal(0, 0.02, size=(6, 2))
    base = {s: {"test1": 0.5 + noise[s, 0], "test2": 0.6 + noise[s, 1]} for s in range(6)}
    runs = {"selective": [_run_with_tests("selective", s, l2) for s, l2 in base.items()],
            "dagger": [_run_with_tests("dagger", s, {t: v + 0.01 * s for t, v in l2.items()})
                       for s, l2 in base.items()],
            "bc": [_run_with_tests("bc", s, l2) for s, l2 in base.items()],
            "thriftydagger": [_run_with_tests("thriftydagger", s, {t: v - 0.2 + 0.003 * s
                                                                   for t, v in l2.items()})
                              for s, l2 in base.items()],
            "lazydagger": [_run_with_tests("lazydagger", s, l2) for s, l2 in base.items()]}
    assert has_beyond(runs) and not has_beyond({"selective": runs["selective"]})
    rows = beyond_table(runs).data.to_dict("records")
    assert [(r["algo"], r["against"]) for r in rows] == [
        ("thriftydagger", "selective"), ("thriftydagger", "dagger"),
        ("lazydagger", "selective"), ("lazydagger", "dagger")]
    thrifty_dagger = np.array([np.mean(list(runs["thriftydagger"][s].summary["test_mean_l2"]
                                            .values()))
                               - np.mean(list(runs["dagger"][s].summary["test_mean_l2"].values()))
                               for s in range(6)])
    assert float(rows[1]["diff_mean"]) == pytest.approx(thrifty_dagger.mean(), abs=1e-4)
    p = scipy_stats.ttest_1samp(thrifty_dagger, 0).pvalue
    assert float(rows[1]["t_p"]) == pytest.approx(p, abs=1e-4)
    finite = sorted(float(r["t_p"]) for r in rows if r["t_p"])
    assert float(rows[1]["holm_p"]) <= min(1.0, len(finite) * p) + 1e-4  # Holm over the family
    assert [r["verdict"] for r in rows[:2]] == ["ThriftyDAgger lower"] * 2
    assert rows[2]["verdict"] == "inconclusive at 6 seeds"  # identical to Selective's


def test_paired_table_lists_every_other_algorithm_per_track(report):
    root, truth, _ = report
    rows = read_csv(root / "report" / "paired_table.csv")
    others = [a for a in ALGOS if a != "selective"]
    assert [(r["track"], r["algo"]) for r in rows] == [(t, a) for t in TRACKS for a in others]
    for row in rows:
        diffs = [truth["selective", s]["summary"]["test_mean_l2"][row["track"]]
                 - truth[row["algo"], s]["summary"]["test_mean_l2"][row["track"]]
                 for s in SEEDS]
        assert row["n"] == str(len(SEEDS))
        assert float(row["diff_mean"]) == pytest.approx(np.mean(diffs), abs=5e-5)


def test_the_iqm_is_the_mean_of_the_middle_half_of_every_seed_and_track():
    """12 scores (4 seeds x 3 tracks): the IQM drops the 3 lowest and 3 highest."""
    from sdagger_cli.report.aggregate import iqm_interval, track_scores

    l2 = {0: (0.1, 0.9, 0.5), 1: (0.2, 0.8, 0.45), 2: (0.3, 0.7, 0.4), 3: (5.0, 0.6, 0.35)}
    runs = [_run_with_tests("selective", s, dict(zip(TRACKS, v, strict=True)))
            for s, v in l2.items()]
    scores = track_scores(runs)
    middle = sorted(v for vs in l2.values() for v in vs)[3:9]
    point, low, high = iqm_interval(scores)
    assert point == pytest.approx(np.mean(middle))
    assert low <= point <= high and high - low > 0.05  # 5.0 is an outlier the IQM ignores
    assert iqm_interval(scores) == (point, low, high)  # the bootstrap's generator is fixed


def test_the_iqm_interval_resamples_seeds_within_each_track():
    """Track A scores 0, track B scores 1, 4 seeds each: a stratified resample always holds
    four of each, so its IQM is always 0.5 (an unstratified one would not be)."""
    from sdagger_cli.report.aggregate import iqm_interval

    point, low, high = iqm_interval({"a": np.zeros(4), "b": np.ones(4)})
    assert point == low == high == 0.5
    point, low, high = iqm_interval({"a": np.array([0.3, 0.4]), "b": np.array([0.5, 0.6])})
    assert point == pytest.approx(0.45) and math.isnan(low) and math.isnan(high)  # 2 seeds


def test_the_aggregate_is_normalised_by_bc_so_a_hard_track_does_not_decide_it():
    """test2 scores ten times the others. DAgger is 20% below BC on test1 and test3 and 10%
    above it on test2: the raw mean follows test2 (DAgger higher), the normalised IQM does
    not (the ratios 0.8 x 8 and 1.1 x 4 keep 0.8 x 5 and 1.1 once: 0.85)."""
    from sdagger_cli.report.aggregate import aggregate_table

    bc, dagger = {"test1": 0.5, "test2": 5.0, "test3": 0.5}, {"test1": 0.4, "test2": 5.5,
                                                              "test3": 0.4}
    runs = {"dagger": [_run_with_tests("dagger", s, dagger) for s in range(4)],
            "bc": [_run_with_tests("bc", s, bc) for s in range(4)]}
    table = aggregate_table(runs)
    rows = {row["algo"]: row for _, row in table.data.iterrows()}
    assert float(rows["dagger"]["mean"]) > float(rows["bc"]["mean"])  # raw: test2 decides
    assert float(rows["dagger"]["iqm"]) == pytest.approx(0.85)
    assert float(rows["bc"]["iqm"]) == 1.0 and rows["bc"]["iqm_low"] == ""
    assert 0.8 <= float(rows["dagger"]["iqm_low"]) <= 0.85 <= float(rows["dagger"]["iqm_high"])
    assert "IQM l2 / BC" in table.shown.columns
    column = list(table.shown.columns).index("IQM l2 / BC")
    assert [table.bold[k, column] for k in range(2)] == [True, False]
    # a seed BC lacks drops out of the other algorithm's scores
    runs["bc"] = runs["bc"][:3]
    assert aggregate_table(runs).data.iloc[0]["scores"] == "9"


def test_aggregate_table_has_one_row_per_algorithm_with_all_its_scores(report):
    root, truth, _ = report
    rows = read_csv(root / "report" / "aggregate_table.csv")
    assert [r["algo"] for r in rows] == list(ALGOS)
    for row in rows:
        scores = [truth[row["algo"], s]["summary"]["test_mean_l2"][t] for s in SEEDS
                  for t in TRACKS]
        assert row["scores"] == str(len(scores)) and row["seeds"] == str(len(SEEDS))
        assert float(row["mean"]) == pytest.approx(np.mean(scores), abs=5e-5)
        assert row["iqm_low"] == row["iqm_high"] == ""  # 2 seeds: too few for a bootstrap


@pytest.mark.parametrize("mean, half, n, positive, expected", [
    (0.2, 0.1, 5, True, "supported"), (-0.2, 0.1, 5, True, "not supported"),
    (0.05, 0.1, 5, True, "inconclusive at 5 seeds"), (-0.2, 0.1, 5, False, "supported"),
    (0.2, 0.1, 5, False, "not supported"), (0.3, float("nan"), 1, True, "inconclusive at 1 seed"),
])
def test_claim_verdicts_need_the_interval_to_exclude_zero(mean, half, n, positive, expected):
    from sdagger_cli.report.claims import verdict

    assert verdict(mean, half, n, positive) == expected


def _claims_run(algo, seed, weakness=None, queries=None, eval_l2=(), tests=None):
    from sdagger_cli.report.read import Run

    rows = []
    for i, l2 in enumerate(eval_l2 or (0.5, 0.5, 0.5)):
        rows.append(IterationRow(iteration=i, eval_mean_l2=l2,
                                 weakness=dict(weakness or {}),
                                 queries_by_class=dict(queries or {}) if i else {}))
    return Run(RunDir.of(Path("/nowhere"), algo, seed), rows, {"test_mean_l2": tests or {}})


def test_claim_measures_on_constructed_runs():
    from sdagger_cli.report.claims import (
        iteration_differences,
        mean_weakness,
        turn_share_margin,
    )

    weakness = {"LL": 0.5, "HL": 0.3, "LR": 0.4, "HR": 0.6, "LS": 0.1, "HS": 0.2}
    assert mean_weakness(_claims_run("selective", 0, weakness)) == pytest.approx(weakness)
    queries = {"safe": 0, "LL": 10, "HL": 20, "LR": 0, "HR": 30, "LS": 20, "HS": 0}
    run = _claims_run("selective", 0, queries=queries)  # 2 iterations of 80 queries each
    assert turn_share_margin(run) == pytest.approx(120 / 160 - 2 / 3)
    ours = [_claims_run("selective", s, eval_l2=(0.5, 0.4, 0.3)) for s in (0, 1)]
    theirs = [_claims_run("safedagger", s, eval_l2=(0.5, 0.45, 0.2 + s)) for s in (1, 0, 2)]
    # seed 0: iterations 1, 2 give -0.05, +0.1; seed 1: -0.05, -0.9 (iteration 0 is pi_0)
    differences = iteration_differences(ours, theirs)
    assert list(differences) == [1, 2]
    assert differences[1] == pytest.approx([-0.05, -0.05])
    assert differences[2] == pytest.approx([0.1, -0.9])


def test_claims_table_has_one_row_per_claim(report):
    root, _, _ = report
    rows = read_csv(root / "report" / "claims_table.csv")
    assert [r["claim"] for r in rows] == [
        *(f"Selective's {t} l2 below SafeDAgger's" for t in TRACKS),
        "Selective better than SafeDAgger in all iterations (train-track eval l2)",
        "LS and HS have the lowest weakness", "Queries concentrate in the turn classes",
        "DAgger beats BC (the premise: interaction repairs what D0 lacks)",
        "EnsembleDAgger's gate adds beyond its ensemble (below DAgger ×5; ours)",
        "ThriftyDAgger's gate adds beyond its ensemble (below DAgger ×5; ours)",
        "The interactive methods leave the road less than BC and DAgger on unseen stress "
        "tracks (ours)"]
    assert all(r["n"] == str(len(SEEDS)) for r in rows)
    verdicts = {"supported", "not supported", f"inconclusive at {len(SEEDS)} seeds"}
    assert all(r["verdict"] in verdicts for r in rows)


def test_closed_loop_figure_bars_are_the_seed_means_with_their_intervals():
    from scipy import stats as scipy_stats

    from sdagger_cli.report.figures import closed_loop_figure
    from sdagger_cli.report.read import Run

    def run(algo, seed, offroad, lateral):
        test = {"test1": {"offroad_per_km": offroad, "mean_abs_lateral_m": lateral},
                "test2": {"offroad_per_km": 2 * offroad, "mean_abs_lateral_m": lateral}}
        return Run(RunDir.of(Path("/nowhere"), algo, seed), [IterationRow(iteration=0)],
                   {"test_mean_l2": {}, "test": test})

    runs = {"selective": [run("selective", 0, 1.0, 0.1), run("selective", 1, 3.0, 0.3)],
            "bc": [run("bc", 0, 0.5, 0.2)]}
    offroad, lateral = closed_loop_figure(runs).axes
    heights = [p.get_height() for p in offroad.patches]
    assert heights == pytest.approx([2.0, 4.0, 0.5, 1.0])  # selective test1, test2; bc
    assert [p.get_height() for p in lateral.patches] == pytest.approx([0.2, 0.2, 0.2, 0.2])
    half = scipy_stats.t.ppf(0.975, 1) * scipy_stats.sem([1.0, 3.0])
    bars = next(c for c in offroad.containers if hasattr(c, "errorbar") and c.errorbar)
    segments = bars.errorbar.lines[2][0].get_segments()  # selective's, one per track
    assert [seg[1][1] - seg[0][1] for seg in segments] == pytest.approx([2 * half, 4 * half])


def test_per_class_figure_draws_the_95_percent_band_over_seeds():
    from scipy import stats as scipy_stats

    from sdagger_cli.report.figures import per_class_l2_figure
    from sdagger_cli.report.read import Run

    def run(seed, ls):
        rows = [IterationRow(iteration=i, val_l2={"LS": ls + i}) for i in range(3)]
        return Run(RunDir.of(Path("/nowhere"), "selective", seed), rows, {"test_mean_l2": {}})

    fig = per_class_l2_figure({"selective": [run(0, 0.2), run(1, 0.6)]})
    ax = fig.axes[0]
    line = next(line for line in ax.get_lines() if line.get_label() == "LS")
    assert list(line.get_ydata()) == pytest.approx([0.4, 1.4, 2.4])
    (band,) = ax.collections  # one class with values: one band
    half = scipy_stats.t.ppf(0.975, 1) * scipy_stats.sem([0.2, 0.6])
    ys = band.get_paths()[0].vertices[:, 1]
    assert 0.4 - half < 0 and ys.min() == 0.0  # clipped at 0: an l2 is never negative
    assert ys.max() == pytest.approx(2.4 + half)
    single = per_class_l2_figure({"selective": [run(0, 0.2)]})
    assert not single.axes[0].collections  # one seed: no interval, no band


def test_detector_figure_splits_the_gated_algorithms_and_bands_each_over_seeds():
    """Left the algorithms that gate their queries on the unsafe head, right the others; each
    line is the per-iteration mean AUROC over seeds, its band the 95% t-interval, its colour
    the algorithm's in every figure (its place in the registry's order)."""
    from scipy import stats as scipy_stats

    from sdagger_cli.report.figures import detector_auroc_figure
    from sdagger_cli.report.read import Run

    def run(algo, seed, first):
        rows = [IterationRow(iteration=i, detector_auroc=first + 0.1 * i) for i in range(3)]
        return Run(RunDir.of(Path("/nowhere"), algo, seed), rows, {"test_mean_l2": {}})

    runs = {"selective": [run("selective", 0, 0.5), run("selective", 1, 0.7)],
            "safedagger": [run("safedagger", 0, 0.6)],
            "dagger": [run("dagger", 0, 0.55), run("dagger", 1, 0.65)],
            "lazydagger": [run("lazydagger", 0, 0.6)],
            "thriftydagger": [run("thriftydagger", 0, 0.6)]}
    gated, other = detector_auroc_figure(runs).axes
    lines = {ax: {line.get_label(): line for line in ax.get_lines()} for ax in (gated, other)}
    assert set(lines[gated]) == {"Selective SafeDAgger (n=2)", "SafeDAgger", "LazyDAgger",
                                 "chance"}  # LazyDAgger's switch is SafeDAgger's P(unsafe)
    assert set(lines[other]) == {"DAgger (n=2)", "ThriftyDAgger", "chance"}
    selective = lines[gated]["Selective SafeDAgger (n=2)"]
    assert list(selective.get_ydata()) == pytest.approx([0.6, 0.7, 0.8])
    assert lines[other]["DAgger (n=2)"].get_color() == "C2"  # third in runs, as elsewhere
    half = scipy_stats.t.ppf(0.975, 1) * scipy_stats.sem([0.5, 0.7])
    (band,) = gated.collections  # SafeDAgger has one seed: no band
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.min() == 0.0 and ys.max() == pytest.approx(0.8 + half)  # clipped at 0


def test_report_readme_rewrites_only_its_folders_block(report, tmp_path, monkeypatch, capsys):
    """`sdagger report DIR --readme README.md`: without DIR's two marker lines it is one line
    naming them, exit 2, nothing written; with them the block between becomes what
    results_block computes from DIR's records, the rest of the README unchanged."""
    from conftest import call_main
    from sdagger_cli.report.read import discover_runs
    from sdagger_cli.report.readme import (
        begin_marker,
        end_marker,
        readme_blocks,
        results_block,
        update_readme,
    )

    root, _, _ = report
    shutil.copytree(root, tmp_path / "results" / "smoke", ignore=shutil.ignore_patterns("report"))
    readme = tmp_path / "README.md"
    readme.write_text("# Title\n\nNo markers here.\n")
    monkeypatch.chdir(tmp_path)
    code, out, err = call_main(monkeypatch, capsys, "report", "results/smoke", "--readme",
                               "README.md")
    assert code == 2 and err.count("\n") == 1 and "README.md" in err
    assert begin_marker("results/smoke") in err and end_marker("results/smoke") in err
    assert readme.read_text() == "# Title\n\nNo markers here.\n"
    assert not (tmp_path / "results" / "smoke" / "report").exists()  # checked before writing

    other = f"{begin_marker('results/other')}\nkept\n{end_marker('results/other')}\n"
    head = f"# Title\n\n{begin_marker('results/smoke')}\nstale\n{end_marker('results/smoke')}\n"
    readme.write_text(head + "\nProse between.\n\n" + other)
    code, out, _ = call_main(monkeypatch, capsys, "report", "results/smoke", "--readme",
                             "README.md", "--tables-only")  # the block needs no figure
    assert code == 0 and "results block of results/smoke rewritten" in out
    blocks = readme_blocks(readme.read_text())
    runs, _ = discover_runs(tmp_path / "results" / "smoke")
    assert blocks == {"results/smoke": results_block(runs, "results/smoke"),
                      "results/other": "kept\n"}
    assert "\nProse between.\n" in readme.read_text()
    before = readme.read_text()
    assert not update_readme(readme, "results/smoke", blocks["results/smoke"])  # unchanged
    assert readme.read_text() == before
