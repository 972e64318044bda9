"""`sdagger compare`: the grid of algorithms x seeds as independent jobs, local or on Ray.

Each job is one :func:`~sdagger_cli.runs.loop.run_experiment` that writes only its own run
directory; a job whose directory holds DONE is skipped, and an interrupted one resumes. The
local executor runs each job in its own child process (at most ``workers`` at once) and needs
nothing running; ``--executor ray`` submits the same function as Ray tasks
(``pip install 'sdagger[ray]'``). Either way a job whose process dies (SIGKILL, out of memory)
is that job's failure alone, and SIGTERM or SIGINT to compare stops every job
(:class:`CompareStopped`).

Test hook (unset in normal use): ``SDAGGER_TEST_JOB_PIDS=<folder>`` makes each local job's
process write ``<algo>.seed_<S>.pid`` (its PID) into that folder as it starts, so the tests
can signal a worker and check that none outlives compare.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from multiprocessing.connection import wait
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
    from sdagger_cli.runs.loop import preflight, with_seed

    configs = {algo: job_config(Job(algo, seeds[0], tuple(overrides), str(results)))
               for algo in algos}
    cost = {algo: preflight(config).relative_cost() for algo, config in configs.items()}
    ordered = sorted(algos, key=lambda algo: -cost[algo])  # longest first: shortest makespan
    jobs = [Job(a, s, tuple(overrides), str(results), configs[a].train.threads,
                configs[a].loop.iterations) for s in seeds for a in ordered]
    for job in jobs:  # a finished or half-done run is reused only under the same config
        check_same_config(with_seed(configs[job.algo], job.seed), job.run.config,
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


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
"""The signals that stop a compare (and every job it runs), leaving the runs resumable."""


class CompareStopped(RunFailed):
    """SIGTERM or SIGINT reached compare: every running job was stopped (its run directory
    stays resumable) and none was started after. The CLI exits with 128 + the signal's number
    (143 for SIGTERM, 130 for SIGINT), as a shell reports a process the signal ended."""

    def __init__(self, signum: int, interrupted: list[Job]):
        self.signum = signum
        self.exit_code = 128 + signum
        self.interrupted = interrupted
        names = f": {', '.join(job.name for job in interrupted)}" if interrupted else ""
        super().__init__(f"compare stopped by {signal.Signals(signum).name}; "
                         f"{len(interrupted)} job(s) interrupted{names}; rerun the same "
                         "compare to resume them")


class _Stop(BaseException):
    """Raised in the main thread by the handler of a stop signal (:func:`stopped_by_signals`)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def stopped_by_signals():
    """While the block runs, SIGTERM and SIGINT raise :class:`_Stop` in the main thread, once
    (a second signal while compare stops its jobs does nothing); off the main thread, nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping: list[int] = []

    def handler(signum, frame):
        if not stopping:
            stopping.append(signum)
            raise _Stop(signum)

    previous = {each: signal.signal(each, handler) for each in STOP_SIGNALS}
    try:
        yield
    finally:
        for each, old in previous.items():
            signal.signal(each, old)


@contextmanager
def _sigint_ignored():
    """SIGINT ignored while the block runs (in the main thread; elsewhere, nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _record(outcome: Outcome, job: Job, result) -> None:
    """File a job's result (a summary) or its exception into ``outcome``."""
    if isinstance(result, RunInUse):
        outcome.in_use.append(job)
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


PIDS_ENV = "SDAGGER_TEST_JOB_PIDS"
"""Test hook (module docstring): a folder each local job's process writes its PID into."""


def _write_pid(job: Job) -> None:
    folder = os.environ.get(PIDS_ENV)
    if folder:
        path = Path(folder) / f"{job.algo}.seed_{job.seed}.pid"
        staged = path.with_name(f".{path.name}.partial")
        staged.write_text(str(os.getpid()))
        os.replace(staged, path)


def _exit_with_parent(parent: int) -> None:
    """A job's process ends when compare's does (even by SIGKILL): no orphan keeps writing."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def job_process(job: Job, parent: int, conn) -> None:
    """The entry of a local job's own process: run the job, send back ("ok", summary),
    ("in_use", why) or ("error", why). SIGINT is ignored here (started so, and kept: a Ctrl-C
    reaches the whole process group), since compare itself stops its jobs, by SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent(parent)
    _write_pid(job)
    try:
        message = ("ok", run_job(job))
    except RunInUse as error:
        message = ("in_use", _one_line(error))
    except BaseException as error:  # one job's failure is reported, not fatal
        message = ("error", _one_line(error))
    conn.send(message)
    conn.close()


@dataclass
class _Running:
    """A local job's process, and what it sent back (None until it has)."""

    job: Job
    process: object
    conn: object
    message: tuple | None = None
    ended: bool = False
    """Its end of the pipe is closed: nothing more to read."""

    @property
    def listening(self) -> bool:
        return self.message is None and not self.ended

    def read(self) -> None:
        try:
            if self.listening and self.conn.poll():
                self.message = self.conn.recv()
        except (EOFError, OSError):  # it ended without a word
            self.ended = True

    def result(self):
        """Its summary, or the exception that stands for its failure."""
        self.process.join()
        self.conn.close()
        if self.message is not None:
            kind, value = self.message
            if kind == "ok":
                return value
            return RunInUse(value) if kind == "in_use" else RunFailed(value)
        code = self.process.exitcode
        if code is not None and code < 0:
            return RunFailed(f"its worker process was killed by {signal.Signals(-code).name}")
        return RunFailed(f"its worker process exited with code {code} before it finished")


def _stop_all(running: list[_Running], grace: float = 30.0) -> None:
    """SIGTERM to every started job's process, SIGKILL to any still there after ``grace`` s;
    each one reaped (none outlives compare)."""
    started = [entry for entry in running if entry.process.pid is not None]
    for entry in started:
        entry.process.terminate()
    deadline = time.monotonic() + grace
    for entry in started:
        entry.process.join(max(deadline - time.monotonic(), 0.0))
        if entry.process.is_alive():
            entry.process.kill()
            entry.process.join()
    for entry in running:
        entry.conn.close()


def run_local(jobs: list[Job], workers: int, bar, outcome: Outcome) -> None:
    """Each job in its own process ('spawn'), at most ``workers`` at once, started in the
    planned order. A process that dies fails its job alone (named with the signal that killed
    it); the others run on. SIGTERM or SIGINT stops every running job and raises
    :class:`CompareStopped`."""
    context = get_context("spawn")
    queue = list(jobs)
    running: list[_Running] = []
    try:
        with watching(jobs, bar):
            while queue or running:
                while queue and len(running) < max(workers, 1):
                    job = queue.pop(0)
                    reader, writer = context.Pipe(duplex=False)
                    process = context.Process(target=job_process, args=(job, os.getpid(), writer),
                                              name=f"sdagger {job.name}", daemon=True)
                    running.append(_Running(job, process, reader))
                    with _sigint_ignored():  # inherited: a Ctrl-C to the process group
                        process.start()      # reaches compare, not its jobs' start-up
                    writer.close()
                ready = wait([r.conn for r in running if r.listening]
                             + [r.process.sentinel for r in running])
                for entry in list(running):
                    if entry.conn in ready:
                        entry.read()
                    if entry.process.sentinel in ready:
                        entry.read()
                        running.remove(entry)
                        _record(outcome, entry.job, entry.result())
                        bar.update()
    except _Stop as stop:
        interrupted = [r.job for r in running if r.process.pid is not None]
        raise CompareStopped(stop.signum, interrupted) from None
    finally:
        _stop_all(running)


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
    except _Stop as stop:
        running = [job for job in jobs if job.run.running]
        for ref in refs:
            ray.cancel(ref, force=True)
        raise CompareStopped(stop.signum, running) from None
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
            except _Stop as stop:  # between two jobs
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
