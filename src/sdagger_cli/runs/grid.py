"""`sdagger compare`: the grid of algorithms x seeds as independent jobs, local or on Ray.

Each job is one :class:`~sdagger_cli.runs.loop.Run` that writes only its own run
directory; a job whose directory holds DONE is skipped, and an interrupted one resumes. The
local executor runs each job in its own child process (at most ``workers`` at once) and needs
nothing running; ``--executor ray`` submits the same function as Ray tasks
(``pip install 'sdagger[ray]'``). Either way a job whose process dies (SIGKILL, out of memory)
is that job's failure alone, and SIGTERM or SIGINT to compare stops every job
(:class:`CompareStopped`).

The jobs are runs.jobs', the executors runs.executors'.
"""

from __future__ import annotations

from pathlib import Path

from sdagger_cli.errors import UserInputError
from sdagger_cli.progress import progress_bar
from sdagger_cli.runs.executors import run_local, run_ray
from sdagger_cli.runs.jobs import (
    CompareStopped,
    Job,
    JobsFailed,
    Outcome,
    Stop,
    job_config,
    stopped_by_signals,
)
from sdagger_cli.runs.rundir import RunDir


def plan(algos: list[str], seeds: list[int], overrides: list[str], results: Path,
         workers: int) -> list[Job]:
    """All jobs of the grid, seed by seed and, within a seed, the costliest algorithm first
    (a seed's records are complete as early as possible, and the long ensemble jobs do not
    finish last alone); the configs, each algorithm's parameters and tracks
    (runs.loop.preflight), and the configs of runs already on disk are checked here, before
    any runs."""

    from sdagger_cli.config.load import check_same_config
    from sdagger_cli.runs.loop import preflight, with_seed

    configs = {algo: job_config(Job(algo, seeds[0], tuple(overrides), str(results)))
               for algo in algos}
    algorithms = {algo: preflight(config) for algo, config in configs.items()}
    cost = {algo: algorithm.relative_cost() for algo, algorithm in algorithms.items()}
    ordered = sorted(algos, key=lambda algo: -cost[algo])  # longest first: shortest makespan
    jobs = [Job(a, s, tuple(overrides), str(results), configs[a].train.threads,
                configs[a].loop.iterations, int(configs[a].train.device.startswith("cuda")))
            for s in seeds for a in ordered]
    for job in jobs:  # a finished or half-done run is reused only under the same config
        check_same_config(with_seed(configs[job.algo], job.seed), job.run.config,
                          "rerun with the same overrides, or give another --results",
                          ignore=unread_keys(algorithms[job.algo], job.run))
    return jobs


def unread_keys(algorithm, run: RunDir) -> tuple[str, ...]:
    """The config keys in which a finished run on disk may differ from the one ``algorithm``
    would make and still be that run: ``loop.protocol`` between ``paper`` and a budget
    protocol, for an algorithm with no gate score (Algorithm.has_gate_score), which runs its
    own rule under each alike. So BC's and DAgger's finished runs under the paper's protocol
    stand beside budget-matched gates in one folder without being run again; an unfinished one
    resumes only under its own config (runs.loop)."""
    from sdagger_cli.algorithms.budget import BUDGET_PROTOCOLS
    from sdagger_cli.config.load import saved_config

    alike = ("paper", *BUDGET_PROTOCOLS)
    if (not run.finished or algorithm.has_gate_score()
            or algorithm.config.loop.protocol not in alike
            or saved_config(run.config).get("loop.protocol") not in alike):
        return ()
    return ("loop.protocol",)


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
    names it at the end. SIGTERM or SIGINT stops every job and raises
    :class:`CompareStopped`."""
    outcome = Outcome(finished=[job for job in jobs if job.run.finished])
    pending = [job for job in jobs if not job.run.finished]
    bar = progress_bar(total=len(jobs), initial=len(outcome.finished), unit="jobs",
                       desc="compare (ray)" if executor == "ray" else "compare",
                       disable=not progress)
    try:
        with stopped_by_signals():
            try:
                if executor == "ray":
                    run_ray(pending, address, workers, bar, outcome)
                else:
                    run_local(pending, workers, bar, outcome)
            except Stop as stop:  # between two jobs
                raise CompareStopped(stop.signum, []) from None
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
