"""The executors of a grid's jobs (runs.jobs): ``local``, each job in its own child process
(at most ``workers`` at once, forked from a fork server), needing nothing running; ``ray``,
the same function as Ray tasks (``pip install 'sdagger[ray]'``). Either way a job whose
process dies (SIGKILL, out of memory) is that job's failure alone.

Test hook (unset in normal use): ``SDAGGER_TEST_JOB_PIDS=<folder>`` makes each local job's
process write ``<algo>.seed_<S>.pid`` (its PID) into that folder as it starts, so the tests
can signal a worker and check that none outlives compare.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context
from multiprocessing.connection import wait
from pathlib import Path

from sdagger_cli.errors import RunFailed, RunInUse, UserInputError
from sdagger_cli.runs.jobs import (
    CompareStopped,
    Job,
    Outcome,
    Stop,
    one_line,
    record,
    run_job,
    sigint_ignored,
    watching,
)

PIDS_ENV = "SDAGGER_TEST_JOB_PIDS"
"""Test hook (module docstring): a folder each local job's process writes its PID into."""


def _write_pid(job: Job) -> None:
    folder = os.environ.get(PIDS_ENV)
    if folder:
        path = Path(folder) / f"{job.algo}.seed_{job.seed}.pid"
        staged = path.with_name(f".{path.name}.partial")
        staged.write_text(str(os.getpid()))
        os.replace(staged, path)


def _exit_with_parent() -> None:
    """A job's process ends when compare's does (even by SIGKILL): no orphan keeps writing.
    Its parent is the fork server, which exits when compare does (compare's end of its pipe
    closes), so the parent changes once compare is gone."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent and parent != 1:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def job_process(job: Job, conn, environ: dict[str, str], cwd: str) -> None:
    """The entry of a local job's own process: run the job, send back ("ok", summary),
    ("in_use", why) or ("error", why). SIGINT is ignored here (started so, and kept: a Ctrl-C
    reaches the whole process group), since compare itself stops its jobs, by SIGTERM. The
    job takes compare's environment and working directory as they are when it starts (a fork
    server keeps its own, from when it started)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.clear()
    os.environ.update(environ)
    os.chdir(cwd)
    _exit_with_parent()
    _write_pid(job)
    try:
        message = ("ok", run_job(job))
    except RunInUse as error:
        message = ("in_use", one_line(error))
    except BaseException as error:  # one job's failure is reported, not fatal
        message = ("error", one_line(error))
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


FORKSERVER_PRELOAD = ["sdagger_cli.runs.jobs", "sdagger_cli.runs.loop", "torch._dynamo",
                      "scipy.stats"]
"""What the fork server imports once, so that no job pays for it: the loop and everything it
imports, and the two that a run imports late (torch.optim's constructor imports torch._dynamo;
the detector's AUROC, scipy.stats)."""


def job_context():
    """The multiprocessing context of local jobs: a fork server ('forkserver') that imports
    :data:`FORKSERVER_PRELOAD` and runs nothing, so that each job starts as a fresh process
    would but for the imports; 'spawn' where the platform has no fork server (Windows)."""
    if "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    context = get_context("forkserver")
    context.set_forkserver_preload(FORKSERVER_PRELOAD)
    return context


def run_local(jobs: list[Job], workers: int, bar, outcome: Outcome) -> None:
    """Each job in its own process (:func:`job_context`), at most ``workers`` at once, started
    in the planned order. A process that dies fails its job alone (named with the signal that
    killed it); the others run on. SIGTERM or SIGINT stops every running job and raises
    :class:`CompareStopped`."""
    context = job_context()
    queue = list(jobs)
    running: list[_Running] = []
    try:
        with watching(jobs, bar):
            while queue or running:
                while queue and len(running) < max(workers, 1):
                    job = queue.pop(0)
                    reader, writer = context.Pipe(duplex=False)
                    process = context.Process(target=job_process,
                                              args=(job, writer, dict(os.environ), os.getcwd()),
                                              name=f"sdagger {job.name}", daemon=True)
                    running.append(_Running(job, process, reader))
                    with sigint_ignored():  # inherited: a Ctrl-C to the process group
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
                        record(outcome, entry.job, entry.result())
                        bar.update()
    except Stop as stop:
        interrupted = [r.job for r in running if r.process.pid is not None]
        raise CompareStopped(stop.signum, interrupted) from None
    finally:
        _stop_all(running)


def run_ray(jobs: list[Job], address: str | None, workers: int, bar, outcome: Outcome) -> None:
    """The same jobs as Ray tasks, one CPU each and the GPUs their device takes (Job.gpus),
    never retried: a task whose worker dies is that job's failure, and rerunning the compare
    resumes it."""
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
        refs = {task.options(name=f"sdagger {job.name}", num_gpus=job.gpus).remote(job): job
                for job in jobs}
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
                    record(outcome, job, result)
                    bar.update()
    except Stop as stop:
        running = [job for job in jobs if job.run.running]
        for ref in refs:
            ray.cancel(ref, force=True)
        raise CompareStopped(stop.signum, running) from None
    finally:
        if started_here:
            ray.shutdown()
