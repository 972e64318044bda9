"""``sdagger report``: the paper's tables and figures, regenerated from a results tree on disk.

Input: one experiment's results tree (:mod:`sdagger_cli.runs.rundir`), each finished run's
rows and summary (:mod:`sdagger_cli.runs.records`) and, optionally, the closed-loop
evaluation states of its iterations. Output, in its report folder
(:func:`sdagger_cli.runs.rundir.report_dir`):

- tables as .md, .csv and .tex: ``query_table`` (paper table "Query to expert"),
  ``weakness_table`` ("Coefficient of weakness for each class"), ``test_tracks_table``
  ("Mean l2-Norm on Unseen Test Track"), with the paper's published values
  (:mod:`sdagger_cli.report.paper_values`) beside ours: :mod:`.tables`; ``aggregate_table``
  (the IQM over seeds and tracks with a stratified-bootstrap interval: :mod:`.aggregate`),
  ``paired_table`` (each algorithm against Selective SafeDAgger, paired over seeds:
  :mod:`.paired`), ``beyond_table`` (each algorithm beyond the paper against the paper's four
  DAgger variants, paired over seeds), ``claims_table`` (each claim of the paper, and ours on
  the stress suite, with its measured verdict: :mod:`.claims`), ``repair_table`` (labels
  until the train-track l2 is repaired: :mod:`.repair`), ``selection_table`` (each seed's
  test-track l2 under every selection rule: :mod:`.selection`), ``iterations_table`` (every
  algorithm's rounds: labels by true class, rollout steps, |D_i|, beta and threshold) and
  ``summary_table`` (budget and cost per algorithm: :mod:`.budget`), ``gates_table`` (what
  each gate did: :mod:`.gates`);
- figures (:mod:`sdagger_cli.report.figures`) as .png and .pdf: ``per_class_l2``,
  ``convergence``, ``paired_iterations`` (DAgger − BC and Selective − SafeDAgger per
  iteration, :mod:`.differences`), ``detector_auroc``, ``queries_per_class``, ``unsafe_map``,
  ``closed_loop`` and ``stress``;
- ``index.md``: what was written, skipped and missing, and warnings (iterations that ended
  on the step cap before spending their queries).

The per-class validation columns (``val_l2_<class>``, ``weakness_<class>``) are over
maneuver classes: every validation sample counts in its maneuver class, safe or not (paper
Eq. class_weak); ``val_l2_safe`` is the mean over the truly safe samples. Columns absent from
an older file read as NaN.

Only finished runs are read; the others are named in :attr:`ReportResult.missing`. Tables
are byte-identical for identical inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from sdagger_cli.io import atomic_write, atomic_write_text
from sdagger_cli.progress import progress_bar
from sdagger_cli.report.aggregate import aggregate_table
from sdagger_cli.report.budget import capped_warnings, iterations_table, summary_table
from sdagger_cli.report.claims import claims_table, has_claims
from sdagger_cli.report.differences import drawable_pairs, paired_iterations_figure
from sdagger_cli.report.figures import (
    closed_loop_figure,
    convergence_figure,
    detector_auroc_figure,
    has_detector,
    per_class_l2_figure,
    queried,
    queries_per_class_figure,
    unsafe_map_figure,
    unsafe_map_iterations,
)
from sdagger_cli.report.gates import gates_table, has_gates
from sdagger_cli.report.names import display_name
from sdagger_cli.report.paired import beyond_table, has_beyond, paired_table
from sdagger_cli.report.read import Run, complete_seeds, discover_runs, not_run
from sdagger_cli.report.repair import repair_table
from sdagger_cli.report.selection import has_selections, selection_table
from sdagger_cli.report.stress import has_stress, stress_figure, stress_table
from sdagger_cli.report.table import Table
from sdagger_cli.report.tables import query_table, unseen_tracks_table, weakness_table
from sdagger_cli.runs.rundir import report_dir as report_dir_of

TABLES = ("query_table", "weakness_table", "test_tracks_table", "aggregate_table",
          "paired_table", "beyond_table", "claims_table", "repair_table", "selection_table",
          "iterations_table", "summary_table", "gates_table", "stress_table")
FIGURES = ("per_class_l2", "convergence", "paired_iterations", "detector_auroc",
           "queries_per_class", "unsafe_map", "closed_loop", "stress")
TABLE_SUFFIXES = (".md", ".csv", ".tex")
FIGURE_SUFFIXES = (".png", ".pdf")


@dataclass
class ReportResult:
    """What :func:`write_report` did: files written, inputs missing, artifacts skipped."""

    results_dir: Path
    report_dir: Path
    written: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    """Runs that could not be read, as ``"<algo>/<seed dir> (why)"``."""
    left_out: list[str] = field(default_factory=list)
    """With ``complete_seeds``: the runs, finished or not, of the seeds that some algorithm
    has not finished, left out on purpose (``"<algo>/<seed dir> (why)"``)."""
    not_run: list[str] = field(default_factory=list)
    """Seeds that other algorithms have and these have not, as ``"<algo>/<seed dir> (not
    run)"``: each table uses the seeds each algorithm has (read.not_run)."""
    skipped: list[str] = field(default_factory=list)
    """Tables and figures not made, as ``"<name> (why)"``."""
    not_redrawn: list[str] = field(default_factory=list)
    """Figures left as they were because only the tables were asked for (``tables_only``)."""
    runs: dict[str, list[int]] = field(default_factory=dict)
    """The complete runs that went into the report: algorithm -> seeds."""
    reported: dict[str, list[Run]] = field(default_factory=dict, repr=False)
    """Those runs themselves (with ``complete_seeds``, after the filter), for the README's
    blocks (:mod:`report.readme`), so that no caller filters them again."""
    warnings: list[str] = field(default_factory=list)
    """Runs whose numbers need care, one line each (see :func:`budget.capped_warnings`)."""
    tables: dict[str, Table] = field(default_factory=dict, repr=False)
    """The tables written, by name, for the README's block (:mod:`report.readme`)."""

    @property
    def complete(self) -> bool:
        return not self.missing

    def lines(self) -> list[str]:
        """What `sdagger report` prints: the folder written, then what was skipped, not
        redrawn, warned about, left out and not run."""
        lines = [f"report: {self.report_dir}  ({len(self.written)} files)"]
        lines += [f"  skipped {item}" for item in self.skipped]
        if self.not_redrawn:
            lines.append(f"  not redrawn (--tables-only): {', '.join(self.not_redrawn)}")
        lines += self.warnings
        if self.left_out:
            lines.append(f"left out (--complete-seeds): {', '.join(self.left_out)}")
        if self.not_run:
            lines.append(f"note: fewer seeds for some algorithms, not run: "
                         f"{', '.join(self.not_run)}")
        return lines

    def missing_line(self) -> str:
        """One line naming everything missing (empty when nothing is)."""
        if not self.missing:
            return ""
        return f"partial results in {self.results_dir}: missing " + "; ".join(self.missing)


def save_figure(fig, stem: Path) -> list[Path]:
    paths = []
    for suffix in FIGURE_SUFFIXES:
        path = stem.with_suffix(suffix)
        fmt = suffix[1:]
        metadata = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
        atomic_write(path, lambda tmp, fmt=fmt, metadata=metadata: fig.savefig(
            tmp, format=fmt, dpi=150, metadata=metadata))
        paths.append(path)
    return paths


def _save_table(table: Table, stem: Path) -> list[Path]:
    paths = []
    for suffix, text in zip(TABLE_SUFFIXES, (table.markdown(), table.csv(), table.latex()),
                            strict=True):
        path = stem.with_suffix(suffix)
        atomic_write_text(path, text)
        paths.append(path)
    return paths


def _artifacts(runs: dict[str, list[Run]]) -> list[tuple[str, str, Callable | None, str]]:
    """(name, kind, builder or None, why skipped) for every table and figure, in order."""
    has_selective = "selective" in runs
    has_tracks = any(run.summary["test_mean_l2"] for rs in runs.values() for run in rs)
    has_tests = any(run.summary.get("test") for rs in runs.values() for run in rs)
    has_eval = any(math.isfinite(run.value(i, "eval_mean_l2"))
                   for rs in runs.values() for run in rs for i in run.iterations)

    def need(ok: bool, builder: Callable, why: str) -> tuple[Callable | None, str]:
        return (builder, "") if ok else (None, why)

    has_queries = any(queried(rs) for rs in runs.values())
    has_states = any(unsafe_map_iterations(rs[0]) for rs in runs.values())
    no_selective = "no complete selective runs"
    return [
        ("query_table", "table", *need(has_selective, query_table, no_selective)),
        ("weakness_table", "table", *need(has_selective, weakness_table, no_selective)),
        ("test_tracks_table", "table",
         *need(has_tracks, unseen_tracks_table, "no test_mean_l2 in any run's summary")),
        ("aggregate_table", "table",
         *need(has_tracks, aggregate_table, "no test_mean_l2 in any run's summary")),
        ("paired_table", "table",
         *need(has_selective and has_tracks and len(runs) > 1, paired_table,
               "needs complete selective runs, another algorithm and test tracks")),
        ("beyond_table", "table",
         *need(has_beyond(runs) and has_tracks, beyond_table,
               "needs an algorithm beyond the paper, one of the paper's and test tracks")),
        ("claims_table", "table", *need(has_claims(runs), claims_table,
                                        "no complete selective runs, nor dagger and bc")),
        ("repair_table", "table",
         *need(has_eval, repair_table, "no train-track eval l2 in any run")),
        ("selection_table", "table",
         *need(has_selections(runs), selection_table,
               "no selections in any run's summary (runs made before protocol 3)")),
        ("iterations_table", "table", iterations_table, ""),
        ("summary_table", "table", summary_table, ""),
        ("gates_table", "table", *need(has_gates(runs), gates_table,
                                       "no gate columns (take-overs, hand-backs, a plan's "
                                       "keys) in any run")),
        ("per_class_l2", "figure", *need(has_selective, per_class_l2_figure, no_selective)),
        ("convergence", "figure",
         *need(has_eval, convergence_figure, "no eval_mean_l2 values in any run")),
        ("paired_iterations", "figure",
         *need(bool(drawable_pairs(runs)), paired_iterations_figure,
               "no seed with a train-track eval l2 at iterations 1..N for both dagger and bc, "
               "nor for both selective and safedagger")),
        ("detector_auroc", "figure",
         *need(has_detector(runs), detector_auroc_figure, "no detector_auroc in any run")),
        ("queries_per_class", "figure",
         *need(has_queries, queries_per_class_figure, "no queries in any run")),
        ("unsafe_map", "figure",
         *need(has_states, unsafe_map_figure, "no closed-loop evaluation states of "
               "iterations 1, N//2 or N in any algorithm's first seed")),
        ("closed_loop", "figure",
         *need(has_tests, closed_loop_figure, "no test-track evaluations in any run's summary")),
        ("stress_table", "table",
         *need(has_stress(runs), stress_table, "no stress tracks in any run's summary")),
        ("stress", "figure",
         *need(has_stress(runs), stress_figure, "no stress tracks in any run's summary")),
    ]


def _index(result: ReportResult) -> str:
    lines = ["# Report", "", "Regenerated by `sdagger report` from the runs on disk.", "",
             "## Runs", ""]
    lines += [f"- {display_name(algo)} ({algo}): seeds {', '.join(map(str, seeds))}"
              for algo, seeds in result.runs.items()]
    if result.warnings:
        lines += ["", "## Warnings", "", *(f"- {item}" for item in result.warnings)]
    lines += ["", "## Files", ""]
    lines += [f"- [{path.name}]({path.name})" for path in result.written]
    for heading, items in (("Skipped", result.skipped),
                           ("Not redrawn (tables only)", result.not_redrawn),
                           ("Missing", result.missing),
                           ("Not run (fewer seeds than other algorithms)", result.not_run)):
        if items:
            lines += ["", f"## {heading}", "", *(f"- {item}" for item in items)]
    return "\n".join(lines) + "\n"


def write_report(
    results_dir: Path, progress: bool = True,
    found: tuple[dict[str, list[Run]], list[str]] | None = None, tables_only: bool = False,
    cost: bool = False, complete_seeds_only: bool = False,
) -> ReportResult:
    """Regenerate every table and figure of ``results_dir`` into its report folder.

    Reads only finished runs; the others are listed in ``ReportResult.missing``. Tables or
    figures that need an absent algorithm are skipped (listed in ``ReportResult.skipped``,
    their stale files removed). Raises :class:`UserInputError` when the directory is missing,
    holds no complete run, or a finished run's rows, summary or evaluation states are corrupt
    (the message names the file). An (algorithm, seed) pair of the grid with no directory
    is in ``ReportResult.not_run``. Runs with iterations that ended on the step cap
    are named in ``ReportResult.warnings``. ``found``: what :func:`discover_runs` already
    returned for ``results_dir``, so that the runs are not read twice. ``tables_only``: draw
    no figure and leave each figure's files as they were (``ReportResult.not_redrawn``); the
    tables and index are rewritten as always, in seconds where the figures take a minute.
    ``cost``: also write cost.md (report.cost), every run's log read before anything is
    written. ``complete_seeds_only``: report only the seeds every algorithm has finished
    (read.complete_seeds), the others in ``ReportResult.left_out``, not missing.
    """
    results_dir = Path(results_dir)
    runs, missing = found or discover_runs(results_dir, progress)
    left_out: list[str] = []
    if complete_seeds_only:
        runs, left_out = complete_seeds(runs, missing, results_dir)
        missing = []
    if cost:
        from sdagger_cli.report.cost import cost_markdown

        cost_text = cost_markdown(runs, str(results_dir))
    out = report_dir_of(results_dir)
    seeds = sorted({run.seed for found in runs.values() for run in found})
    result = ReportResult(results_dir, out, missing=missing, left_out=left_out,
                          not_run=not_run(results_dir, seeds if complete_seeds_only else None),
                          runs={algo: [run.seed for run in rs] for algo, rs in runs.items()},
                          reported=runs,
                          warnings=capped_warnings(runs))
    artifacts = _artifacts(runs)
    for name, kind, builder, why in progress_bar(artifacts, desc="report", unit="artifact",
                                         disable=not progress):
        stem = out / name
        suffixes = TABLE_SUFFIXES if kind == "table" else FIGURE_SUFFIXES
        if tables_only and kind == "figure":
            result.not_redrawn.append(name)
            continue
        if builder is None:
            result.skipped.append(f"{name} ({why})")
            for suffix in suffixes:
                stem.with_suffix(suffix).unlink(missing_ok=True)
            continue
        built = builder(runs)
        if kind == "table":
            result.tables[name] = built
            result.written += _save_table(built, stem)
        else:
            result.written += save_figure(built, stem)
    cost_file = out / "cost.md"
    if cost:
        atomic_write_text(cost_file, cost_text)
    if cost_file.exists():  # written now, or kept from an earlier --cost: the index lists it
        result.written.append(cost_file)
    index = out / "index.md"
    atomic_write_text(index, _index(result))
    result.written.append(index)
    return result
