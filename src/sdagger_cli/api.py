"""The Python API: what the ``sdagger`` command does, as functions.

    import sdagger_cli as sd

    config = sd.load_config(["experiment=smoke"])
    env = sd.make_env("test1", config)                    # a gymnasium env
    summary = sd.run_experiment("selective", seed=0, overrides=["experiment=smoke"])
    sd.write_report("results/smoke")

Every name here is re-exported by ``sdagger_cli`` on first use (``import sdagger_cli`` stays
light). The CLI (:mod:`sdagger_cli.cli`) calls these same functions. Bad input raises
:class:`sdagger_cli.errors.UserInputError` with the CLI's one-line message.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdagger_cli.errors import UserInputError

if TYPE_CHECKING:
    from sdagger_cli.config.schema import Config
    from sdagger_cli.learning.policy import Learner
    from sdagger_cli.report.build import ReportResult
    from sdagger_cli.runs.jobs import Job, Outcome
    from sdagger_cli.sim.env import TrackEnv
    from sdagger_cli.sim.expert import Expert

__all__ = ["Grid", "evaluate", "load_config", "load_policy", "make_env", "make_expert",
           "plan_grid", "run_experiment", "run_grid", "write_report"]

RESULTS = Path("results")
"""The default base folder: runs go to ``<results>/<experiment>/<algo>/seed_<S>/``."""


def load_config(overrides: Sequence[str] = (), algo: str | None = None) -> Config:
    """The composed, type-checked and validated config: ``conf/`` plus Hydra ``key=value``
    ``overrides`` (e.g. ``["experiment=smoke", "expert.v_cruise=12"]``); ``algo`` also selects
    an algorithm and its ``conf/algo/<algo>.yaml`` parameters."""
    from sdagger_cli.config.load import load_config as compose

    return compose(list(overrides), algo=algo)


def make_env(track: str = "train", config: Config | None = None) -> TrackEnv:
    """The gymnasium env (``sdagger/Track-v0``) on a shipped track name or a track YAML path;
    ``config`` defaults to :func:`load_config` ``()``."""
    from sdagger_cli.sim.env import TrackEnv

    return TrackEnv(track=track, config=config or load_config())


def make_expert(env: TrackEnv) -> Expert:
    """The paper's expert pi* (section *Expert Policy*) for ``env``'s track and config:
    ``expert.act(env.state)`` is its (steering, target speed) at the car's state."""
    from sdagger_cli.sim.expert import Expert

    return Expert(env.track, env.cfg.expert)


def load_policy(path: str | Path, config: Config | None = None) -> Learner:
    """A trained policy: a checkpoint ``.pt``, or a run's ``iter_<i>/`` or ``best/`` folder
    (an ensemble when it holds several members), checked against ``config``'s camera ROI and
    read with ``weights_only=True``."""
    from sdagger_cli.learning.checkpoint import load_learner

    return load_learner(Path(path), config or load_config())


def evaluate(policy: Learner, track: str = "train", config: Config | None = None,
             samples: int | None = None, seed: int = 0) -> dict[str, Any]:
    """Closed-loop evaluation (what ``sdagger eval`` prints): ``policy`` drives ``track``
    alone for ``samples`` steps (default ``eval.samples``); the result holds ``mean_l2``
    (Eq. *l2_norm_metric*), ``offroad_per_km``, the detector's figures and per-class l2
    (learning.figures.ClosedLoopEvaluation's figures, by name)."""
    import numpy as np

    from sdagger_cli.learning.evaluate import evaluate_closed_loop
    from sdagger_cli.sim.env import load_track_for

    config = config or load_config()
    load_track_for(track, config.vehicle)
    return evaluate_closed_loop(policy, config, np.random.default_rng(seed), track,
                                samples).to_dict()


def run_experiment(algo: str, seed: int = 0, overrides: Sequence[str] = (),
                   results: str | Path = RESULTS, resume: bool = False, force: bool = False,
                   progress: bool = True, config: Config | None = None) -> dict[str, Any]:
    """One algorithm, one seed (Algorithm 1: D0, pi_0, N aggregation iterations, the best pi_i
    on the test tracks) into ``<results>/<experiment>/<algo>/seed_<seed>/``; returns its
    summary.json. ``config``: an already loaded config for ``algo`` (else
    :func:`load_config` ``(overrides, algo)``); giving both is refused in one line, since the
    overrides would be silently ignored."""
    from sdagger_cli.runs.loop import Run

    if config is not None and overrides:
        raise UserInputError("run_experiment: give overrides or config, not both (a loaded "
                             "config already holds its overrides)")
    config = config or load_config(overrides, algo=algo)
    out = Path(results) / config.experiment
    return Run(config, seed, out, resume, force).execute(progress)


@dataclass(frozen=True)
class Grid:
    """A planned grid of (algorithm, seed) jobs: everything checked, nothing written."""

    jobs: list[Job]
    folder: Path
    """``<results>/<experiment>``: where the runs and the report go."""
    executor: str
    workers: int

    def run(self, address: str | None = None, progress: bool = True, log=print) -> Outcome:
        """Run the jobs (finished ones are skipped, a failed one does not stop the others:
        :class:`sdagger_cli.runs.jobs.JobsFailed` names it at the end)."""
        from sdagger_cli.runs.grid import run_grid as run

        return run(self.jobs, self.executor, address, self.workers, progress, log)

    def lines(self) -> list[str]:
        """The plan in words (``sdagger compare --plan``): the folder, then per algorithm,
        the costliest first, its seeds finished, running in another process (skipped, as
        :func:`sdagger_cli.runs.grid.run_grid` skips them) and left to run."""
        from sdagger_cli.report.fmt import seed_ranges

        def state(job: Job) -> str:
            return "finished" if job.run.finished else "running" if job.run.running else "to run"

        seeds: dict[str, dict[str, list[int]]] = {}  # algo -> state -> seeds, in plan order
        for job in self.jobs:
            seeds.setdefault(job.algo, {}).setdefault(state(job), []).append(job.seed)
        finished = sum(len(by_state.get("finished", [])) for by_state in seeds.values())
        out = [f"compare: {len(self.jobs)} job(s) in {self.folder}, {finished} finished"]
        for algo, by_state in seeds.items():
            out.append(f"  {algo}: " + "; ".join(
                f"{word} {seed_ranges(sorted(by_state[word]))}"
                for word in ("finished", "running", "to run") if word in by_state))
        return out


def plan_grid(algos: Sequence[str] | None = None, seeds: int = 1, overrides: Sequence[str] = (),
              results: str | Path = RESULTS, executor: str = "local",
              workers: int = 2) -> Grid:
    """Check and plan ``algos`` (default: every registered one) x seeds 0..``seeds``-1, the
    costliest algorithm of a seed first; nothing is written."""
    from sdagger_cli.algorithms import available
    from sdagger_cli.runs.grid import check_grid, plan

    names = list(algos) if algos is not None else available()
    check_grid(names, seeds, executor)
    folder = Path(results) / load_config(overrides).experiment
    jobs = plan(names, list(range(seeds)), list(overrides), folder, workers)
    return Grid(jobs, folder, executor, workers)


def run_grid(algos: Sequence[str] | None = None, seeds: int = 1, overrides: Sequence[str] = (),
             results: str | Path = RESULTS, executor: str = "local", address: str | None = None,
             workers: int = 2, progress: bool = True) -> Outcome:
    """``sdagger compare``: :func:`plan_grid`, then run it (``executor`` local processes or
    ``ray``)."""
    grid = plan_grid(algos, seeds, overrides, results, executor, workers)
    grid.folder.mkdir(parents=True, exist_ok=True)
    return grid.run(address, progress)


def write_report(folder: str | Path, progress: bool = True, **kwargs: Any) -> ReportResult:
    """``sdagger report``: every table (.md, .csv, .tex) and figure (.png, .pdf) of an
    experiment folder (e.g. ``results/paper``) into its ``report/``, from the run records
    alone."""
    from sdagger_cli.report.build import write_report as build

    return build(Path(folder), progress=progress, **kwargs)
