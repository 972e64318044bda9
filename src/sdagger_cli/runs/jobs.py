"""One job of a grid (an algorithm and a seed: runs.loop.Run into its own run
directory), what a grid did with its jobs (:class:`Outcome`), and how a grid stops: SIGTERM or
SIGINT to compare stops every job (:class:`CompareStopped`). runs.executors runs the jobs,
runs.grid plans them."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sdagger_cli.errors import RunFailed, RunInUse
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
    gpus: int = 0
    """GPUs its device takes (1 on CUDA): a Ray task asks for them, since Ray hides every GPU
    from a task that asks for none (and auto would quietly become the CPU there)."""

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

    from sdagger_cli.runs.loop import Run

    before = torch.get_num_threads()
    torch.set_num_threads(job.threads)
    try:
        return Run(job_config(job), job.seed, Path(job.results), resume=True).execute(
            progress=False)
    finally:
        torch.set_num_threads(before)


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


class Stop(BaseException):
    """Raised in the main thread by the handler of a stop signal (:func:`stopped_by_signals`)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def stopped_by_signals():
    """While the block runs, SIGTERM and SIGINT raise :class:`Stop` in the main thread, once
    (a second signal while compare stops its jobs does nothing); off the main thread, nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping: list[int] = []

    def handler(signum, frame):
        if not stopping:
            stopping.append(signum)
            raise Stop(signum)

    previous = {each: signal.signal(each, handler) for each in STOP_SIGNALS}
    try:
        yield
    finally:
        for each, old in previous.items():
            signal.signal(each, old)


@contextmanager
def sigint_ignored():
    """SIGINT ignored while the block runs (in the main thread; elsewhere, nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def record(outcome: Outcome, job: Job, result) -> None:
    """File a job's result (a summary) or its exception into ``outcome``."""
    if isinstance(result, RunInUse):
        outcome.in_use.append(job)
    elif isinstance(result, BaseException):
        outcome.failed.append((job, one_line(result)))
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


