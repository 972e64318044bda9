"""Faults in `compare` stay inside one job (fault class 6): a local job's process killed
by SIGKILL fails that job alone, and the same compare resumes it; SIGTERM or SIGINT to compare
stops every job's process and exits with 128 + the signal, naming it in one line.

The jobs' PIDs come from the test hook of runs.executors (SDAGGER_TEST_JOB_PIDS). The waits are
bounded only so that a broken build cannot hang the suite; nothing here is timed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sdagger_cli.runs.executors import FORKSERVER_PRELOAD, PIDS_ENV, job_context
from sdagger_cli.runs.grid import compare, plan
from sdagger_cli.runs.jobs import JobsFailed
from sdagger_cli.runs.rundir import RunDir
from test_experiment import copy_shared

SMOKE = ["experiment=smoke"]
ALGOS = ["bc", "dagger"]
HANG_GUARD_S = 1800.0
"""Only against a hang: far beyond what any step here takes on a loaded machine."""


def alive(pid: int) -> bool:
    """Whether ``pid`` is a process that still runs (a zombie, already dead, is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return state not in ("Z", "X")


def wait_for(condition, what: str, process: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + HANG_GUARD_S
    while not condition():
        if process is not None and process.poll() is not None:
            pytest.fail(f"compare ended before {what}: {process.stderr.read()}")
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.01)


def pid_file(folder: Path, algo: str) -> Path:
    return folder / f"{algo}.seed_0.pid"


def kill_leftovers(folder: Path) -> None:
    """After a failed assertion: no worker of this test outlives it."""
    for path in folder.glob("*.pid"):
        pid = int(path.read_text())
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_a_sigkilled_local_worker_fails_its_job_only_and_the_same_compare_resumes_it(
        smoke_grid, tmp_path, monkeypatch):
    """dagger's process is SIGKILLed mid-job (its first row written): bc, running beside it,
    finishes with DONE; compare names dagger/seed_0 and the signal; rerun, it resumes dagger
    alone to DONE."""
    pids, results = tmp_path / "pids", tmp_path / "smoke"
    pids.mkdir()
    copy_shared(smoke_grid["results"], results)  # the jobs, not the shared start, are tested
    monkeypatch.setenv(PIDS_ENV, str(pids))
    dagger, bc = RunDir.of(results, "dagger", 0), RunDir.of(results, "bc", 0)
    killed: list[int] = []

    def kill_dagger() -> None:
        deadline = time.monotonic() + HANG_GUARD_S
        while time.monotonic() < deadline and not killed:
            if pid_file(pids, "dagger").is_file() and dagger.iterations.is_file():
                pid = int(pid_file(pids, "dagger").read_text())
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            time.sleep(0.01)

    killer = threading.Thread(target=kill_dagger, daemon=True)
    killer.start()
    with pytest.raises(JobsFailed) as caught:
        compare(ALGOS, 1, SMOKE, results, workers=2, progress=False)
    killer.join(HANG_GUARD_S)
    assert killed, "dagger's worker was never found to kill"
    outcome = caught.value.outcome
    assert [(job.name, why) for job, why in outcome.failed] == \
        [("dagger/seed_0", "its worker process was killed by SIGKILL")]
    assert str(caught.value) == ("1 job(s) failed: dagger/seed_0 (its worker process was "
                                 "killed by SIGKILL); rerun the same compare to resume them")
    assert [summary["algo"] for summary in outcome.summaries] == ["bc"]
    assert bc.finished and not dagger.finished and dagger.iterations.is_file()
    assert not alive(killed[0]) and not dagger.running

    again = compare(ALGOS, 1, SMOKE, results, workers=2, progress=False)
    assert [job.name for job in again.finished] == ["bc/seed_0"]
    assert [summary["algo"] for summary in again.summaries] == ["dagger"]
    assert dagger.finished


@pytest.mark.parametrize("signum, to_group", [(signal.SIGTERM, False), (signal.SIGINT, True)],
                         ids=["SIGTERM to compare", "SIGINT to its process group (Ctrl-C)"])
def test_a_signal_to_compare_stops_every_worker_and_is_named(smoke_grid, tmp_path, signum,
                                                             to_group):
    """Once both jobs' processes run, the signal: compare exits with 128 + signum and one line
    naming the signal and the interrupted jobs, no traceback; no worker is left alive, none
    holds its run directory and none wrote DONE."""
    pids, base = tmp_path / "pids", tmp_path / "results"
    pids.mkdir()
    copy_shared(smoke_grid["results"], base / "smoke")
    env = {**os.environ, PIDS_ENV: str(pids), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    process = subprocess.Popen(
        [sys.executable, "-m", "sdagger_cli", "compare", "--algos", ",".join(ALGOS),
         "--workers", "2", "--results", str(base), *SMOKE],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True,  # its own process group, as a shell's job
    )
    try:
        wait_for(lambda: all(pid_file(pids, algo).is_file() for algo in ALGOS),
                 "both jobs' processes to start", process)
        workers = [int(pid_file(pids, algo).read_text()) for algo in ALGOS]
        if to_group:
            os.killpg(process.pid, signum)
        else:
            os.kill(process.pid, signum)
        out, err = process.communicate(timeout=HANG_GUARD_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 128 + signum, err
    assert "Traceback" not in err
    names = ", ".join(job.name for job in plan(ALGOS, [0], SMOKE, base / "smoke", 2))
    assert err.strip().splitlines()[-1] == (
        f"sdagger: error: compare stopped by {signal.Signals(signum).name}; 2 job(s) "
        f"interrupted: {names}; rerun the same compare to resume them")
    try:
        assert [pid for pid in workers if alive(pid)] == []
    finally:
        kill_leftovers(pids)
    for algo in ALGOS:
        run = RunDir.of(base / "smoke", algo, 0)
        assert not run.finished and not run.running


def test_a_sigkilled_compare_takes_its_workers_with_it(smoke_grid, tmp_path):
    """Even SIGKILL, which compare cannot catch: each job's process sees its parent gone and
    ends, so no orphan goes on writing into the results."""
    pids = tmp_path / "pids"
    pids.mkdir()
    copy_shared(smoke_grid["results"], tmp_path / "results" / "smoke")
    env = {**os.environ, PIDS_ENV: str(pids), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    process = subprocess.Popen(
        [sys.executable, "-m", "sdagger_cli", "compare", "--algos", ",".join(ALGOS),
         "--workers", "2", "--results", str(tmp_path / "results"), *SMOKE],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True,
    )
    try:
        wait_for(lambda: all(pid_file(pids, algo).is_file() for algo in ALGOS),
                 "both jobs' processes to start", process)
        workers = [int(pid_file(pids, algo).read_text()) for algo in ALGOS]
        os.kill(process.pid, signal.SIGKILL)
        process.wait(HANG_GUARD_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stderr.close()
    try:
        wait_for(lambda: not any(alive(pid) for pid in workers), "the orphaned workers to end")
    finally:
        kill_leftovers(pids)


def _send_imported(names, conn) -> None:
    """A job process's view: which of ``names`` were imported before it ran anything."""
    conn.send([name for name in names if name in sys.modules])
    conn.close()


def test_a_local_job_starts_with_the_fork_servers_imports_done():
    """Each local job is forked from a server that has imported FORKSERVER_PRELOAD, so no job
    imports the loop, torch._dynamo or scipy.stats itself (multiprocessing skips a preload
    name that fails to import without a word: a renamed module would show here)."""
    context = job_context()
    if context.get_start_method() != "forkserver":
        pytest.skip("no fork server on this platform: each job is spawned")
    reader, writer = context.Pipe(duplex=False)
    process = context.Process(target=_send_imported, args=(FORKSERVER_PRELOAD, writer))
    process.start()
    writer.close()
    assert reader.recv() == FORKSERVER_PRELOAD
    process.join()
    assert process.exitcode == 0
