"""Reading a results tree for the report: its finished runs and what is missing.

The layout is :mod:`sdagger_cli.runs.rundir`'s and the files are
:mod:`sdagger_cli.runs.records`'; this module only adds the report's view of a run
(:class:`Run`: its rows as a DataFrame by iteration, NaN where undefined) and the list of
runs that could not be read (:func:`discover_runs`).
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sdagger_cli.errors import UserInputError
from sdagger_cli.progress import progress_bar
from sdagger_cli.report.names import algo_order
from sdagger_cli.runs.records import (
    SAME_CONFIG_IGNORES,
    IterationRow,
    check_run,
    config_differences,
    load_summary,
    read_iterations,
    read_run_config,
    recorded_config,
    report_view,
    run_facts,
)
from sdagger_cli.runs.records import rows_frame as records_frame
from sdagger_cli.runs.rundir import RunDir, find_runs

NAN = float("nan")


@dataclass
class Run:
    """One finished run: its rows (by iteration), its summary, its directory and its
    config.yaml as a mapping (empty where a test builds a run without one).

    ``frame`` is the rows as a DataFrame indexed by iteration: numbers as floats (NaN where
    undefined or absent from an older file), text columns as str ('' where absent).
    """

    run_dir: RunDir
    rows: list[IterationRow]
    summary: dict[str, Any]
    config: dict[str, Any] = field(default_factory=dict, repr=False)
    frame: pd.DataFrame = field(init=False, repr=False)

    def __post_init__(self) -> None:
        frame = records_frame(self.rows, missing_text="")
        frame.index = pd.Index([row.iteration for row in self.rows], name="iteration")
        self.frame = frame

    @property
    def algo(self) -> str:
        return self.run_dir.algo

    @property
    def seed(self) -> int:
        return self.run_dir.seed

    @property
    def iterations(self) -> list[int]:
        return [row.iteration for row in self.rows]

    @property
    def final_iteration(self) -> int:
        return self.rows[-1].iteration

    def value(self, iteration: int, column: str) -> float:
        """One number of row ``iteration``; NaN where undefined or there is no such row."""
        if iteration not in self.frame.index:
            return NAN
        return float(self.frame.at[iteration, column])

    def text(self, iteration: int, column: str) -> str:
        """One text column of row ``iteration``; '' where there is no such row."""
        return self.frame.at[iteration, column] if iteration in self.frame.index else ""

    def total(self, column: str, first: int = 0) -> float:
        """The sum of ``column`` over the rows from ``first`` on; NaN when none has a value."""
        values = self.frame.loc[self.frame.index >= first, column]
        return float(values.sum(min_count=1))


def tested_tracks(runs: Sequence[Run]) -> list[str]:
    """The unseen test tracks any of ``runs`` was tested on (summary's ``test_mean_l2``),
    sorted: the tracks a per-track table or claim reads."""
    return sorted({track for run in runs for track in run.summary["test_mean_l2"]})


def mean_over_seeds(runs: Sequence[Run], columns: Sequence[str]) -> pd.DataFrame:
    """Per iteration (index) the mean over the seeds that have a value of each column."""
    frames = [run.frame[list(columns)] for run in runs]
    if not frames:
        return pd.DataFrame(columns=list(columns), dtype=float)
    return pd.concat(frames).groupby(level=0).mean()


def discover_runs(
    results_dir: Path, progress: bool = False
) -> tuple[dict[str, list[Run]], list[str]]:
    """Read every finished run under ``results_dir``: (algo -> runs by seed, missing items).

    A run directory (:func:`sdagger_cli.runs.rundir.find_runs`) that is unfinished, or lacks
    its rows, summary or config, is missing, as ``"<run> (why)"``. An (algorithm, seed) pair
    with no directory at all is not missing but not run (:func:`not_run`): a study may give
    some algorithms fewer seeds.

    Every finished run is checked in full before this returns, so that a damaged record stops
    the report before it writes anything: its rows, summary and config against the run
    record's schema (:func:`sdagger_cli.runs.records.check_run`), its evaluation states
    (:func:`read_eval_states`); then the runs together: one ``protocol_version`` in the
    folder, and one config for the seeds of each algorithm (:func:`check_alike`).
    """
    results_dir = Path(results_dir)
    if not results_dir.exists():
        raise UserInputError(f"results directory {results_dir} does not exist")
    if not results_dir.is_dir():
        raise UserInputError(f"results directory {results_dir} is a file, not a directory")
    candidates = find_runs(results_dir)
    if not candidates:
        pattern = RunDir.of(Path(), "<algo>", "<S>").name  # "<algo>/<its seed folder>"
        raise UserInputError(
            f"no runs in {results_dir}: expected {pattern}/ directories "
            "(written by `sdagger run` or `sdagger compare`)"
        )
    order = algo_order(run.algo for run in candidates)
    candidates.sort(key=lambda run: (order.index(run.algo), run.seed))
    runs: dict[str, list[Run]] = {}
    missing: list[str] = []
    for run_dir in progress_bar(candidates, desc="reading runs", unit="run", disable=not progress):
        if not run_dir.finished:
            missing.append(f"{run_dir.name} (no {run_dir.done.name}: unfinished run)")
            continue
        absent = [p.name for p in (run_dir.iterations, run_dir.summary, run_dir.config)
                  if not p.exists()]
        if absent:
            missing.append(f"{run_dir.name} (no {' or '.join(absent)})")
            continue
        run = read_run(run_dir)
        runs.setdefault(run.algo, []).append(run)
    if not runs:
        raise UserInputError(
            f"no complete runs in {results_dir}: missing " + "; ".join(missing)
        )
    check_alike([run for found in runs.values() for run in found])
    return {algo: runs[algo] for algo in algo_order(runs)}, missing


def read_run(run_dir: RunDir) -> Run:
    """One finished run, every file checked (rows, summary, config and evaluation states,
    alone and against each other)."""
    rows = read_iterations(run_dir.iterations)
    summary = load_summary(run_dir.summary)
    config = read_run_config(run_dir.config)
    facts = run_facts(config, str(run_dir.config))
    check_run(rows, summary, facts, run_dir.algo, run_dir.seed, str(run_dir.iterations),
              str(run_dir.summary))
    for row in rows:
        path = run_dir.eval_states(row.iteration)
        if path.exists():
            _, unsafe = read_eval_states(path, facts.eval_samples)
            share = round(float(unsafe.mean()), 6)
            if row.eval_unsafe_share is not None and abs(share - row.eval_unsafe_share) > 1e-6:
                raise UserInputError(
                    f"{path}: its unsafe states are a share {share}, but "
                    f"{run_dir.iterations} row {row.iteration} has eval_unsafe_share "
                    f"{row.eval_unsafe_share}")
    return Run(run_dir, rows, report_view(summary), config)


def check_alike(runs: list[Run]) -> None:
    """Runs that one report may hold: all of one ``protocol_version`` (a config.yaml without
    it is version 1), and the seeds of each algorithm of one config, but for the keys that
    differ by seed (records.PER_SEED_KEYS). One line naming the two config files and the keys
    otherwise."""
    if not runs:
        return
    first = runs[0]
    version = first.config.get("protocol_version", 1)
    for run in runs[1:]:
        if run.config.get("protocol_version", 1) != version:
            raise UserInputError(
                f"{run.run_dir.config}: protocol_version "
                f"{run.config.get('protocol_version', 1)}, but {first.run_dir.config} has "
                f"{version}: one report never mixes protocol versions (report each version's "
                "runs from their own folder)")
    by_algo: dict[str, tuple[RunDir, dict]] = {}
    for run in runs:
        run_dir = run.run_dir
        flat = recorded_config(run.config, str(run_dir.config))
        if run_dir.algo not in by_algo:
            by_algo[run_dir.algo] = (run_dir, flat)
            continue
        other, other_flat = by_algo[run_dir.algo]
        keys = config_differences(other_flat, flat, ignore=SAME_CONFIG_IGNORES)
        if keys:
            shown = ", ".join(f"{key} ({other_flat.get(key, '<absent>')!r} -> "
                              f"{flat.get(key, '<absent>')!r})" for key in keys[:3])
            more = f" and {len(keys) - 3} more" if len(keys) > 3 else ""
            raise UserInputError(
                f"{run_dir.config}: the seeds of {run_dir.algo} differ in config: {shown}{more}"
                f" against {other.config}; a report averages the seeds of one config (rerun "
                "them alike, or report them from separate folders)")


def complete_seeds(runs: dict[str, list[Run]], missing: list[str], results_dir: Path
                   ) -> tuple[dict[str, list[Run]], list[str]]:
    """Only the seeds that every algorithm with a run directory under ``results_dir`` has
    finished (``sdagger report --complete-seeds``): what a study commits seed by seed while
    later seeds run. Returns (those runs by algorithm, every run left out, as ``"<run>
    (why)"``); UserInputError when no seed is complete."""
    candidates = find_runs(Path(results_dir))
    algos = {run.algo for run in candidates}
    finished = {(algo, run.seed) for algo, found in runs.items() for run in found}
    seeds = sorted({seed for _, seed in finished
                    if all((algo, seed) in finished for algo in algos)})
    if not seeds:
        raise UserInputError(f"no seed in {results_dir} that every algorithm there "
                             f"({', '.join(algo_order(algos))}) has finished")
    kept = {algo: [run for run in found if run.seed in seeds] for algo, found in runs.items()}
    left_out = [f"{run.run_dir.name} (seed {run.seed} is not finished by every algorithm)"
                for found in runs.values() for run in found if run.seed not in seeds]
    return kept, [*missing, *left_out]


def not_run(results_dir: Path, seeds: list[int] | None = None) -> list[str]:
    """The (algorithm, seed) pairs of the grid with no run directory, as ``"<run> (not run)"``:
    seeds that some algorithm under ``results_dir`` has and this one has not (only
    ``seeds``, when given)."""
    candidates = find_runs(Path(results_dir))
    seeds = sorted({run.seed for run in candidates} if seeds is None else seeds)
    present = {(run.algo, run.seed) for run in candidates}
    return [f"{RunDir.of(Path(results_dir), algo, seed).name} (not run)"
            for algo in algo_order(run.algo for run in candidates) for seed in seeds
            if (algo, seed) not in present]


MAX_STATES_BYTES = 256 << 20
"""A run's evaluation states are eval.samples states (10000: ~100 KiB); arrays over 256 MiB
unpacked are refused unread."""


def read_eval_states(path: Path, samples: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, 2) [m], unsafe (n,) bool) of pi_i's closed-loop evaluation states
    (:meth:`sdagger_cli.runs.rundir.RunDir.eval_states`): finite positions, unsafe 0/1, and
    ``samples`` states (the run's eval.samples) where given; one line naming the file else."""
    path = Path(path)
    where = f"{path}: not a readable {path.name}"
    if path.is_dir() or (path.exists() and not path.is_file()):
        raise UserInputError(f"{path}: is not a file ({path.name} expected)")
    try:
        with zipfile.ZipFile(path) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
        if unpacked > MAX_STATES_BYTES:
            raise UserInputError(f"{where} ({unpacked} bytes unpacked, at most "
                                 f"{MAX_STATES_BYTES >> 20} MiB)")
        with np.load(path, allow_pickle=False) as data:
            x, y, unsafe = (np.asarray(data[key]) for key in ("x", "y", "unsafe"))
    except KeyError as error:
        raise UserInputError(f"{where} (no array {error})") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile,
            NotImplementedError) as error:
        reason = (str(error).splitlines() or [type(error).__name__])[0]
        if "pickle" in reason or "zip file" in reason:  # a file that is no .npz
            reason = "not an .npz archive of x, y and unsafe"
        raise UserInputError(f"{where} ({reason[:120]})") from None
    if not all(np.issubdtype(a.dtype, np.number) or a.dtype == bool for a in (x, y, unsafe)):
        raise UserInputError(f"{path}: x, y and unsafe are not numeric arrays")
    if x.ndim != 1 or not x.shape == y.shape == unsafe.shape:
        raise UserInputError(f"{path}: x, y and unsafe are not 1-d arrays of one length")
    if samples is not None and len(x) != samples:
        raise UserInputError(f"{path}: {len(x)} states, but the run's eval.samples is {samples}")
    if not len(x):
        raise UserInputError(f"{path}: no states")
    if np.iscomplexobj(x) or np.iscomplexobj(y) or not (np.isfinite(x).all()
                                                        and np.isfinite(y).all()):
        raise UserInputError(f"{path}: x and y are not all finite positions")
    if unsafe.dtype != bool and not np.isin(unsafe, (0, 1)).all():
        raise UserInputError(f"{path}: unsafe is not all 0 or 1")
    return np.column_stack([x, y]).astype(np.float64), unsafe.astype(bool)
