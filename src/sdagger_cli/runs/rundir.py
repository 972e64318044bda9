"""The results tree: the one owner of its layout, its locks and its ``DONE`` markers.

::

    <results>/
      <algo>/seed_<S>/          RunDir: one run of one algorithm for one seed
        config.yaml             the resolved config, written first
        iterations.csv          one row per completed iteration (runs.records), its commit point
        manifest.json           the digest of each file a committed iteration wrote
                                (runs.manifest), written just before its row
        iter_<i>/policy_*.pt    the learner of iteration i (learning.checkpoint)
        iter_<i>/eval_states.npz  pi_i's closed-loop states on the train track (x, y, l2, unsafe)
        iter_<i>/detector.pt    its dedicated safety network, algo.detector_network=dedicated
        best/                   a copy of the best iter_<i>/
        data/                   the D' shards (data.store)
        detector_data/          own drives' shards, algo.detector=own_drive (algorithms.detector)
        algorithm_state/iter_<i>.npz  what iteration i added to an algorithm's memory
                                (Algorithm.iteration_state: ThriftyDAgger's Q_risk data)
        log.txt  summary.json
        DONE                    written last
      _shared/<key>/seed_<S>/   SharedDir: D0, the validation set and pi_0 of one seed
      report/                   `sdagger report`'s output

Nothing here imports torch or numpy: the report reads the tree through it too.
"""

from __future__ import annotations

import fcntl
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from sdagger_cli.errors import RunInUse, UserInputError
from sdagger_cli.io import atomic_write_text

SEED_DIR = re.compile(r"^seed_(\d+)$")
SHARED = "_shared"
REPORT = "report"


@contextmanager
def file_lock(path: Path, wait: bool = True, busy: str = "",
              error: type[Exception] = UserInputError) -> Iterator[None]:
    """An exclusive flock on ``path`` (created); ``wait=False`` raises ``error(busy)`` at once
    when another process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise error(busy or f"{path} is locked by another process") from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


LOG_STAMP = "%Y-%m-%d %H:%M:%S"
"""How each line of a run's log.txt starts (time.strftime): written by runs.loop, read by
report.cost."""


@dataclass(frozen=True)
class RunDir:
    """``<results>/<algo>/seed_<S>/`` (module docstring)."""

    path: Path

    @classmethod
    def of(cls, results: Path, algo: str, seed: int) -> RunDir:
        return cls(Path(results) / algo / f"seed_{seed}")

    @property
    def algo(self) -> str:
        return self.path.parent.name

    @property
    def seed(self) -> int:
        match = SEED_DIR.match(self.path.name)
        if not match:
            raise ValueError(f"{self.path} is not a seed_<S> directory")
        return int(match.group(1))

    @property
    def results(self) -> Path:
        """``<results>``, the folder the run was laid out in (its study's declaration,
        runs.records.preregistration, lies there)."""
        return self.path.parent.parent

    @property
    def name(self) -> str:
        """``<algo>/seed_<S>``, as messages name a run."""
        return f"{self.algo}/{self.path.name}"

    # -- files ------------------------------------------------------------------------------
    @property
    def config(self) -> Path:
        return self.path / "config.yaml"

    @property
    def iterations(self) -> Path:
        return self.path / "iterations.csv"

    @property
    def manifest(self) -> Path:
        return self.path / "manifest.json"

    @property
    def summary(self) -> Path:
        return self.path / "summary.json"

    @property
    def log(self) -> Path:
        return self.path / "log.txt"

    @property
    def done(self) -> Path:
        return self.path / "DONE"

    @property
    def data(self) -> Path:
        return self.path / "data"

    @property
    def algorithm_data(self) -> Path:
        """What an algorithm labels and keeps beside D_i (algorithms.base.Algorithm.start_run):
        the own drives of algo.detector=own_drive (algorithms.detector)."""
        return self.path / "detector_data"

    @property
    def best(self) -> Path:
        return self.path / "best"

    def iteration_dir(self, iteration: int) -> Path:
        return self.path / f"iter_{iteration:03d}"

    def algorithm_state(self, iteration: int) -> Path:
        """What iteration ``iteration`` added to the algorithm's memory (Algorithm.
        iteration_state), written before its row commits; outside iter_<i>/, so best/ never
        copies it."""
        return self.path / "algorithm_state" / f"iter_{iteration:03d}.npz"

    def eval_states(self, iteration: int) -> Path:
        """pi_i's closed-loop evaluation on the train track: per step x, y (m), l2 and unsafe
        (the paper's Fig. 3, "Convergence rate", draws them on the track)."""
        return self.iteration_dir(iteration) / "eval_states.npz"

    @property
    def finished(self) -> bool:
        return self.done.is_file()

    @property
    def _lock(self) -> Path:
        return self.path.parent / f".{self.path.name}.lock"

    @property
    def running(self) -> bool:
        """Whether a process holds this run now (its lock is taken), in any process."""
        try:
            handle = open(self._lock)
        except OSError:
            return False
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(handle, fcntl.LOCK_UN)
            return False

    def completed_iterations(self) -> int:
        """Aggregation iterations committed so far (rows of iterations.csv after row 0)."""
        try:
            with open(self.iterations, "rb") as handle:
                return max(sum(1 for _ in handle) - 2, 0)
        except OSError:
            return 0

    # -- life cycle -------------------------------------------------------------------------
    def check(self, resume: bool, force: bool) -> None:
        """An existing run directory is an error unless --resume or --force says what to do."""
        if resume and force:
            raise UserInputError("give --resume or --force, not both")
        if not (resume or force) and self.path.exists() and any(self.path.iterdir()):
            state = "finished" if self.finished else "unfinished"
            raise UserInputError(
                f"{self.path} already holds an {state} run; pass --resume to continue it "
                "or --force to start again"
            )

    def prepare(self, force: bool) -> None:
        """The directory, made (emptied first under ``force``); :meth:`check` has passed."""
        if force and self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True, exist_ok=True)

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        """One process per run directory: a second one fails at once instead of interleaving."""
        lock = self._lock
        with file_lock(lock, wait=False, error=RunInUse,
                       busy=f"{self.path} is in use by another sdagger process"):
            try:
                yield
            finally:
                lock.unlink(missing_ok=True)

    def keep_best(self, iteration: int) -> None:
        """best/ becomes a copy of iter_<iteration>/ (staged, then renamed into place)."""
        staging = self.path / ".best.partial"
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(self.iteration_dir(iteration), staging)
        shutil.rmtree(self.best, ignore_errors=True)
        staging.rename(self.best)

    def mark_done(self) -> None:
        atomic_write_text(self.done, "")


def find_runs(results: Path) -> list[RunDir]:
    """Every ``<algo>/seed_<S>/`` directory under ``results`` (finished or not), by algorithm
    then seed; ``_shared``, ``report`` and hidden folders are not algorithms."""
    found = []
    for algo_dir in sorted(Path(results).iterdir()):
        if not algo_dir.is_dir() or algo_dir.name == REPORT or algo_dir.name[0] in "._":
            continue
        for seed_dir in sorted(algo_dir.iterdir()):
            if seed_dir.is_dir() and SEED_DIR.match(seed_dir.name):
                found.append(RunDir(seed_dir))
    return sorted(found, key=lambda run: (run.algo, run.seed))


def report_dir(results: Path) -> Path:
    return Path(results) / REPORT


@dataclass(frozen=True)
class SharedDir:
    """``<results>/_shared/<key>/seed_<S>/``: D0, the validation set and pi_0 of one seed,
    for every algorithm run with the same ``key`` (runs.shared)."""

    path: Path

    @classmethod
    def of(cls, results: Path, key: str, seed: int) -> SharedDir:
        return cls(Path(results) / SHARED / key / f"seed_{seed}")

    @property
    def d0(self) -> Path:
        return self.path / "d0"

    @property
    def validation(self) -> Path:
        return self.path / "validation"

    @property
    def pi0(self) -> Path:
        return self.path / "pi0.pt"

    @property
    def pi0_metrics(self) -> Path:
        return self.path / "pi0.json"

    def member(self, member_seed: int) -> Path:
        """An ensemble's extra initial member, trained on D0 from ``member_seed``."""
        return self.path / "members" / f"member_{member_seed}.pt"

    @property
    def finished(self) -> bool:
        return (self.path / "DONE").exists()

    def mark_done(self) -> None:
        atomic_write_text(self.path / "DONE", "")

    def locked(self):
        """Serialises the processes that would build the same shared start."""
        return file_lock(self.path.parent / f".{self.path.name}.lock")

    def member_locked(self, member_seed: int, wait: bool = True):
        """Serialises the processes that would train the same initial member; ``wait=False``
        raises :class:`LockBusy` at once when another process holds it."""
        path = self.member(member_seed)
        return file_lock(path.parent / f".{path.name}.lock", wait=wait, error=LockBusy)


class LockBusy(Exception):
    """A lock another process holds (only with ``wait=False``; never reaches the user)."""
