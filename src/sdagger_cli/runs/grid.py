"""`sdagger compare`: the grid of algorithms x seeds as independent jobs, local or on Ray.

Each job is one :func:`~sdagger_cli.runs.loop.run_experiment` that writes only its own run
directory; a job whose directory holds DONE is skipped, and an interrupted one resumes. The
local executor runs jobs in parallel processes and needs nothing running; ``--executor ray``
submits the same function as Ray tasks (``pip install 'sdagger[ray]'``).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from tqdm import tqdm

from sdagger_cli.errors import UserInputError


@dataclass(frozen=True)
class Job:
    algo: str
    seed: int
    overrides: tuple[str, ...]
    results: str
    threads: int = 1


def job_config(job: Job):
    from sdagger_cli.config.load import load_config

    return load_config([*job.overrides], algo=job.algo)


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


def is_done(job: Job) -> bool:
    from sdagger_cli.runs.rundir import RunDir

    return RunDir.of(Path(job.results), job.algo, job.seed).finished


def plan(algos: list[str], seeds: list[int], overrides: list[str], results: Path,
         workers: int) -> list[Job]:
    """All jobs of the grid, the costliest algorithms first; the configs, each algorithm's
    parameters, and the configs of runs already on disk are checked here, before any runs."""

    from sdagger_cli.config.load import check_same_config
    from sdagger_cli.runs.loop import build_algorithm
    from sdagger_cli.runs.rundir import RunDir

    threads = max(1, (os.cpu_count() or 1) // max(workers, 1))
    configs = {algo: job_config(Job(algo, seeds[0], tuple(overrides), str(results)))
               for algo in algos}
    cost = {algo: build_algorithm(config).relative_cost() for algo, config in configs.items()}
    ordered = sorted(algos, key=lambda algo: -cost[algo])  # longest first: shortest makespan
    jobs = [Job(a, s, tuple(overrides), str(results), configs[a].train.threads or threads)
            for a in ordered for s in seeds]
    for job in jobs:  # a finished or half-done run is reused only under the same config
        check_same_config(configs[job.algo],
                          RunDir.of(Path(job.results), job.algo, job.seed).config,
                          "rerun with the same overrides, or give another --results")
    return jobs


def run_local(jobs: list[Job], workers: int, progress: bool = True) -> list[dict]:
    pending = [j for j in jobs if not is_done(j)]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc="compare",
               disable=not progress)
    results = []
    if workers <= 1:
        for job in pending:
            results.append(run_job(job))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_job, job): job for job in pending}
            for future in as_completed(futures):
                results.append(future.result())
                bar.update()
    bar.close()
    return results


def run_ray(jobs: list[Job], address: str | None, workers: int, progress: bool = True):
    try:
        import ray
    except ImportError:
        raise UserInputError(
            "--executor ray needs Ray: pip install 'sdagger[ray]' (or 'ray>=2.9')"
        ) from None
    pending = [j for j in jobs if not is_done(j)]
    started_here = not ray.is_initialized()
    if started_here:
        options = {"address": address} if address else {"num_cpus": max(workers, 1)}
        ray.init(include_dashboard=False, log_to_driver=False, **options)
    try:
        task = ray.remote(num_cpus=1)(run_job)
        refs = [task.remote(job) for job in pending]
        bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc="compare (ray)",
                   disable=not progress)
        results = []
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            results.extend(ray.get(ready))
            bar.update(len(ready))
        bar.close()
        return results
    finally:
        if started_here:
            ray.shutdown()


def compare(algos: list[str], seeds: int, overrides: list[str], results: Path,
            executor: str = "local", address: str | None = None, workers: int = 2,
            progress: bool = True) -> list[dict]:
    """Run the grid; returns the summaries of the jobs run now (done ones are skipped)."""
    from sdagger_cli.algorithms import get_algorithm

    for algo in algos:
        get_algorithm(algo)
    if seeds < 1:
        raise UserInputError("--seeds must be at least 1")
    if executor not in ("local", "ray"):
        raise UserInputError(f"--executor must be local or ray, got {executor!r}")
    jobs = plan(algos, list(range(seeds)), overrides, results, workers)
    if executor == "ray":
        return run_ray(jobs, address, workers, progress)
    return run_local(jobs, workers, progress)
