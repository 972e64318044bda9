"""`sdagger compare`: the grid of algorithms x seeds as independent jobs, local or on Ray.

Each job is one :func:`~sdagger_cli.runs.loop.run_experiment` that writes only its own run
directory; a job whose directory holds DONE is skipped, and an interrupted one resumes. The
local executor runs jobs in parallel processes and needs nothing running; ``--executor ray``
submits the same function as Ray tasks (``pip install 'sdagger[ray]'``).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

from sdagger_cli.errors import RunFailed, RunInUse, UserInputError
from sdagger_cli.progress import progress_bar
from sdagger_cli.runs.rundir import RunDir


@dataclass(frozen=True)
class Job:
    algo: str
    seed: int
    overrides: tuple[str, ...]
    results: str
    threads: int = 1
    iterations: int = 0
    """loop.iterations of its config (for the progress line)."""

    @property
    def run(self) -> RunDir:
        return RunDir.of(Path(self.results), self.algo, self.seed)

    @property
    def name(self) -> str:
        return self.run.name


def job_config(job: Job):
    from sdagger_cli.config.load import load_config
    from sdagger_cli.runs.loop import resolve_hardware

    return resolve_hardware(load_config([*job.overrides], algo=job.algo))


def run_job(job: Job) -> dict:
    """Run one (algorithm, seed) to completion, resuming whatever an earlier attempt left."""
    import torch

    from sdagger_cli.runs.loop import run_experiment

    before = torch.get_num_threads()
    torch.set_num_threads(job.threads)
    try:
        return run_experiment(job_config(job), job.seed, Path(job.results), resume=True,
                              progress=False)
    finally:
        torch.set_num_threads(before)


def plan(algos: list[str], seeds: list[int], overrides: list[str], results: Path,
         workers: int) -> list[Job]:
    """All jobs of the grid, seed by seed and, within a seed, the costliest algorithm first
    (a seed's records are complete as early as possible, and the long ensemble jobs do not
    finish last alone); the configs, each algorithm's parameters and tracks
    (runs.loop.preflight), and the configs of runs already on disk are checked here, before
    any runs."""

    from sdagger_cli.config.load import check_same_config
    from sdagger_cli.runs.loop import preflight

    threads = max(1, (os.cpu_count() or 1) // max(workers, 1))
    configs = {algo: job_config(Job(algo, seeds[0], tuple(overrides), str(results)))
               for algo in algos}
    cost = {algo: preflight(config).relative_cost() for algo, config in configs.items()}
    ordered = sorted(algos, key=lambda algo: -cost[algo])  # longest first: shortest makespan
    jobs = [Job(a, s, tuple(overrides), str(results), configs[a].train.threads or threads,
                configs[a].loop.iterations) for s in seeds for a in ordered]
    for job in jobs:  # a finished or half-done run is reused only under the same config
        check_same_config(configs[job.algo], job.run.config,
                          "rerun with the same overrides, or give another --results")
    return jobs


@dataclass
class Outcome:
    """What one ``compare`` did with each job of its grid."""

    summaries: list[dict] = field(default_factory=list)
    """summary.json of each job run to completion now."""
    finished: list[Job] = field(default_factory=list)
    """Skipped: already finished (DONE)."""
    in_use: list[Job] = field(default_factory=list)
    """Skipped: another sdagger process holds the run directory (another compare)."""
    failed: list[tuple[Job, str]] = field(default_factory=list)
    """Failed now, with why (one line); the next identical compare resumes them."""

    def lines(self) -> list[str]:
        out = []
        if self.finished:
            out.append(f"skipped {len(self.finished)} finished job(s): "
                       + ", ".join(job.name for job in self.finished))
        if self.in_use:
            out.append(f"skipped {len(self.in_use)} job(s) in use by another sdagger process: "
                       + ", ".join(job.name for job in self.in_use)
                       + "; rerun this compare once it ends to check them")
        return out


class JobsFailed(RunFailed):
    """Some jobs of a compare failed; the others ran to the end."""

    def __init__(self, outcome: Outcome):
        self.outcome = outcome
        failures = "; ".join(f"{job.name} ({why})" for job, why in outcome.failed)
        super().__init__(f"{len(outcome.failed)} job(s) failed: {failures}; rerun the same "
                         "compare to resume them")


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _record(outcome: Outcome, job: Job, result) -> None:
    """File a job's result (a summary) or its exception into ``outcome``."""
    if isinstance(result, RunInUse):
        outcome.in_use.append(job)
    elif isinstance(result, BrokenProcessPool):
        outcome.failed.append((job, "its worker process died"))
    elif isinstance(result, BaseException):
        outcome.failed.append((job, _one_line(result)))
    else:
        outcome.summaries.append(result)


def job_status(jobs: list[Job]) -> str:
    """The iteration each running job has committed, read from its run directory."""
    running = [job for job in jobs if job.run.running]
    return ", ".join(f"{job.algo} s{job.seed} {job.run.completed_iterations()}/"
                     f"{job.iterations}" for job in running)


@contextmanager
def watching(jobs: list[Job], bar, period: float = 2.0):
    """While the block runs, show the running jobs' iterations on ``bar`` every ``period`` s."""
    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(period):
            bar.set_postfix_str(job_status(jobs))

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def run_local(jobs: list[Job], workers: int, bar, outcome: Outcome) -> None:
    if workers <= 1:
        with watching(jobs, bar):
            for job in jobs:
                try:
                    result = run_job(job)
                except (KeyboardInterrupt, SystemExit):
                    raise
                except BaseException as error:  # one job's failure is reported, not fatal
                    result = error
                _record(outcome, job, result)
                bar.update()
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool, \
            watching(jobs, bar):
        futures = {pool.submit(run_job, job): job for job in jobs}
        for future in as_completed(futures):
            error = future.exception()
            _record(outcome, futures[future], error if error is not None else future.result())
            bar.update()


def run_ray(jobs: list[Job], address: str | None, workers: int, bar, outcome: Outcome) -> None:
    """The same jobs as Ray tasks, one CPU each, never retried: a task whose worker dies is
    that job's failure, and rerunning the compare resumes it."""
    try:
        import ray
    except ImportError:
        raise UserInputError(
            "--executor ray needs Ray: pip install 'sdagger[ray]' (or 'ray>=2.9')"
        ) from None
    started_here = not ray.is_initialized()
    if started_here:
        options = {"address": address} if address else {"num_cpus": max(workers, 1)}
        ray.init(include_dashboard=False, log_to_driver=False, **options)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_job)
        refs = {task.options(name=f"sdagger {job.name}").remote(job): job for job in jobs}
        with watching(jobs, bar):
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for ref in ready:
                    job = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.WorkerCrashedError:
                        result = RuntimeError("its Ray worker died")
                    except ray.exceptions.RayTaskError as error:
                        result = error.cause if error.cause is not None else error
                    except ray.exceptions.RayError as error:
                        result = error
                    _record(outcome, job, result)
                    bar.update()
    finally:
        if started_here:
            ray.shutdown()


def check_grid(algos: list[str], seeds: int, executor: str) -> None:
    """The grid's own arguments: known algorithms, at least one seed, a known executor (Ray
    importable when asked for). One line each, before anything else."""
    import importlib.util

    from sdagger_cli.algorithms import get_algorithm

    if not algos:
        raise UserInputError("--algos: give at least one algorithm")
    for algo in algos:
        get_algorithm(algo)
    if seeds < 1:
        raise UserInputError("--seeds must be at least 1")
    if executor not in ("local", "ray"):
        raise UserInputError(f"--executor must be local or ray, got {executor!r}")
    if executor == "ray" and importlib.util.find_spec("ray") is None:
        raise UserInputError(
            "--executor ray needs Ray: pip install 'sdagger[ray]' (or 'ray>=2.9')"
        )


def run_grid(jobs: list[Job], executor: str = "local", address: str | None = None,
             workers: int = 2, progress: bool = True, log=print) -> Outcome:
    """Run the planned jobs. Finished jobs and jobs another process holds are skipped
    (``log`` says which); a failed job does not stop the others, and :class:`JobsFailed`
    names it at the end."""
    outcome = Outcome(finished=[job for job in jobs if job.run.finished])
    pending = [job for job in jobs if not job.run.finished]
    bar = progress_bar(total=len(jobs), initial=len(outcome.finished), unit="jobs",
                       desc="compare (ray)" if executor == "ray" else "compare",
                       disable=not progress)
    try:
        if executor == "ray":
            run_ray(pending, address, workers, bar, outcome)
        else:
            run_local(pending, workers, bar, outcome)
    finally:
        bar.close()
    for line in outcome.lines():
        log(line)
    if outcome.failed:
        raise JobsFailed(outcome)
    return outcome


def compare(algos: list[str], seeds: int, overrides: list[str], results: Path,
            executor: str = "local", address: str | None = None, workers: int = 2,
            progress: bool = True, log=print) -> Outcome:
    """The grid in one call: :func:`check_grid`, :func:`plan` (every check, nothing written),
    then :func:`run_grid`."""
    check_grid(algos, seeds, executor)
    jobs = plan(algos, list(range(seeds)), overrides, results, workers)
    return run_grid(jobs, executor, address, workers, progress, log)
