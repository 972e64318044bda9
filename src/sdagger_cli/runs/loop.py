"""One run of one algorithm for one seed: Algorithm 1's loop, shared by every algorithm.

1. the shared start (runs.shared): D0, the validation set and pi_0, the same for every
   algorithm of the seed;
2. N iterations, each aggregating T queries (D_i = D_{i-1} + D') and retraining;
3. the pi_i that ``loop.select`` picks (runs.select; the paper's: the best over the validation
   set), evaluated on the test tracks, beside the pi_i of every other rule.

Everything is written into one RunDir (runs.rundir): a row of iterations.csv is the commit
point of its iteration, and DONE is written last. A killed run resumes from its last
completed iteration with the same results, since every draw comes from a named seed stream
(runs.seeds) and what an algorithm keeps across iterations (ThriftyDAgger's Q_risk data) is
saved with each iteration (Algorithm.iteration_state) and replayed on resume.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

from sdagger_cli.algorithms import get_algorithm
from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.detector import OwnDrives, check_detector, weakness_on_own_drives
from sdagger_cli.algorithms.rollout import collect, drive_alone
from sdagger_cli.config.load import changed_keys, check_same_config, parse_params, save_config
from sdagger_cli.config.schema import Config
from sdagger_cli.config.world import EnvConfig
from sdagger_cli.data.samples import Samples
from sdagger_cli.data.store import Dataset
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_npz, place, read_npz
from sdagger_cli.learning.checkpoint import load_learner, save_learner
from sdagger_cli.learning.cuda import device_record
from sdagger_cli.learning.evaluate import evaluate_closed_loop, torch_threads, validation_report
from sdagger_cli.learning.members import resolve_member_workers
from sdagger_cli.learning.policy import (
    Learner,
    describe_host,
    driver_of,
    fit_loss,
    resolve_device,
)
from sdagger_cli.learning.precision import resolve_precision
from sdagger_cli.progress import progress_bar
from sdagger_cli.runs import manifest
from sdagger_cli.runs.records import (
    IterationRow,
    build_summary,
    read_iterations,
    run_facts,
    write_iterations,
    write_summary,
)
from sdagger_cli.runs.rundir import LOG_STAMP, RunDir
from sdagger_cli.runs.seeds import numpy_rng, torch_rng
from sdagger_cli.runs.select import choices
from sdagger_cli.runs.shared import shared_members, shared_start
from sdagger_cli.runs.tracker import Tracker, make_tracker
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env


def build_algorithm(config: Config) -> Algorithm:
    """The algorithm named by ``config.loop.algo``, its parameters checked up front."""
    cls = get_algorithm(config.loop.algo)
    return cls(config, parse_params(cls.Params, config.algo, cls.name))


def resolve_hardware(config: Config) -> Config:
    """``config`` with what the machine decides written in, as the run's config.yaml records
    it: ``train.device`` and ``train.device_name`` (auto: cpu, or cuda:N and its GPU's name,
    learning.cuda.device_record), ``train.precision`` (auto: fp32 or bf16) and
    ``train.member_workers`` (null: a count)."""
    train = config.train
    device = resolve_device(train.device)
    name, gpu = device_record(device)
    precision = resolve_precision(train.precision, device)
    return replace(config, train=replace(train, device=name, device_name=gpu,
                                         precision=precision,
                                         member_workers=resolve_member_workers(config)))


TRAIN_TRACK = "train"
"""The track the loop collects on (D0, the aggregation rollouts, the evaluations of pi_i)."""


def preflight(config: Config) -> Algorithm:
    """Everything a run needs, resolved before its first sample: the train track and every
    ``loop.test_tracks`` and ``loop.stress_tracks`` entry (loaded for ``config.vehicle``, so
    a geometry or turning-radius problem shows too), and the algorithm with its parameters; an
    ``env.cameras`` other than the default, which a run would ignore, is refused.
    Raises UserInputError (one line) on the first problem; returns the algorithm. Cheap
    (well under a second): call it before creating anything on disk."""
    from sdagger_cli.sim.env import load_track_for

    if config.env.cameras != EnvConfig().cameras:
        raise UserInputError(
            f"config: env.cameras={config.env.cameras} is not used by a run (its envs render "
            "on request: data.cameras for D0, loop.query_cameras for queries); set those")
    loaded = {}  # each track is loaded (built and checked) once
    for option, tracks in (("loop.test_tracks", config.loop.test_tracks),
                           ("loop.stress_tracks", config.loop.stress_tracks)):
        for track in tracks:
            try:
                if track not in loaded:
                    loaded[track] = load_track_for(track, config.vehicle)
            except UserInputError as error:
                raise UserInputError(f"config: {option}: {error}") from None
    if TRAIN_TRACK not in loaded:
        loaded[TRAIN_TRACK] = load_track_for(TRAIN_TRACK, config.vehicle)
    check_derived(config, [TRAIN_TRACK, *config.loop.test_tracks, *config.loop.stress_tracks],
                  loaded)
    algorithm = build_algorithm(config)
    check_detector(algorithm, config)
    return algorithm


def check_derived(config: Config, tracks: list[str], loaded: dict | None = None) -> None:
    """What the config implies beyond its ranges, checked before any work: the device exists,
    the network fits the camera ROI (built on the meta device), and each track's ground
    texture fits its bound (sim.camera.texture_shape); ``loaded`` holds tracks already loaded
    for ``config.vehicle``, by name."""
    from sdagger_cli.learning.model import check_model
    from sdagger_cli.learning.policy import resolve_device
    from sdagger_cli.sim.camera import texture_shape
    from sdagger_cli.sim.env import load_track_for

    resolve_device(config.train.device)
    check_model(config.model, (config.camera.roi_height, config.camera.roi_width))
    loaded = loaded or {}
    for name in dict.fromkeys(tracks):
        track = loaded[name] if name in loaded else load_track_for(name, config.vehicle)
        texture_shape(track, config.camera.texture_resolution_m)


def with_seed(config: Config, seed: int) -> Config:
    """``config`` as the run of ``seed`` records it (config.yaml's ``seed``)."""
    return replace(config, seed=seed)


def run_experiment(config: Config, seed: int, results: Path, resume: bool = False,
                   force: bool = False, progress: bool = True) -> dict:
    """Run ``config.loop.algo`` for ``seed``; returns summary.json's contents. Everything is
    checked (:func:`preflight`) before anything is written. ``config.seed`` becomes ``seed``
    (config.yaml records the seed that ran), and torch trains on ``train.threads`` threads."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise UserInputError(f"--seed must be a non-negative integer, got {seed!r}")
    config = resolve_hardware(with_seed(config, seed))
    algorithm = preflight(config)
    run = RunDir.of(results, algorithm.name, seed)
    run.check(resume, force)
    with run.exclusive(), torch_threads(config.train.threads):
        return _run_locked(config, algorithm, seed, Path(results), run, resume, force,
                           progress)


@dataclass
class _State:
    """Where the loop stands: the rows so far, D_i, the current learner and its report, and
    its own drives."""

    rows: list[IterationRow]
    dataset: Dataset
    samples: Samples
    learner: Learner
    validation: dict
    earlier_wall_s: float
    own_drives: OwnDrives


def _run_locked(config: Config, algorithm: Algorithm, seed: int, results: Path, run: RunDir,
                resume: bool, force: bool, progress: bool) -> dict:
    unverified = None
    if resume:
        reselect = run.finished and changed_keys(config, run.config) == ["loop.select"]
        if not reselect:
            check_same_config(config, run.config)
            if run.finished:
                return json.loads(run.summary.read_text())
        if run.iterations.exists():  # every file the resume reads, before anything is written
            unverified = manifest.verify(run, len(read_iterations(run.iterations)) - 1)
        if reselect:
            _unfinish_to_reselect(config, run)
    run.prepare(resume, force)
    save_config(config, run.config)
    with open(run.log, "a") as log_file:
        def log(message: str) -> None:
            try:
                log_file.write(f"{time.strftime(LOG_STAMP)} {message}\n")
                log_file.flush()
            except OSError as error:  # a full disk: the error names the log, not nothing
                place(error, run.log)
                raise

        log(f"host: {describe_host(resolve_device(config.train.device))}")
        if unverified:
            log(unverified)
        start = time.perf_counter()
        d0, validation_set, pi0, pi0_val, pi0_eval = shared_start(config, seed, results,
                                                                  log=log)
        tracker = make_tracker(config.logger, run.path)
        try:
            state = _start(config, algorithm, seed, results, run, d0, validation_set, pi0,
                           pi0_val, pi0_eval, log, tracker)
            _iterate(config, algorithm, seed, run, state, validation_set, progress, log,
                     tracker)
            return _finish(config, algorithm.name, seed, run, state, start, log, tracker)
        finally:
            tracker.close()


def _unfinish_to_reselect(config: Config, run: RunDir) -> None:
    """A finished run resumed with another ``loop.select`` only: selection is a choice among
    the checkpoints made (runs.select), so the run is reopened (DONE removed first, then
    config.yaml takes the new rule) and its resume, finding every iteration done, tests and
    records again exactly as a run made with the new rule (the same streams), wall_s aside."""
    with open(run.log, "a") as log_file:
        log_file.write(f"{time.strftime(LOG_STAMP)} reselecting with loop.select="
                       f"{config.loop.select}\n")
    run.done.unlink()
    save_config(config, run.config)


def _start(config, algorithm, seed, results: Path, run: RunDir, d0, validation_set, pi0,
           pi0_val, pi0_eval, log, tracker: Tracker) -> _State:
    """Resume after the last completed iteration, or write row 0 for the initial learner."""
    rows = read_iterations(run.iterations) if run.iterations.exists() else []
    completed = max(len(rows) - 1, 0)
    dataset = Dataset(run.data, completed)  # a killed round's shard is dropped unread
    dataset.truncate(completed)
    own_drives = OwnDrives(config, algorithm, run.detector_data, partial(numpy_rng, seed),
                           partial(torch_rng, seed), len(rows))
    own_drives.keep(len(rows))
    resuming = bool(rows)
    if resuming:
        learner = load_learner(run.iteration_dir(completed), config)
        validation = validation_report(learner, validation_set, config.labels)
        log(f"resuming after iteration {completed}")
    else:
        log("the initial learner: pi_0, or what the algorithm builds from it and D0")
        learner = algorithm.initial_learner(
            pi0, d0, torch_rng(seed, "init"), partial(shared_members, config, seed, results, d0))
        learner = own_drives.after_fit(learner, 0)
        validation = (pi0_val if learner is pi0 else
                      validation_report(learner, validation_set, config.labels))
        evaluation = pi0_eval if learner is pi0 else evaluate_closed_loop(
            learner, config, numpy_rng(seed, "eval0"), "train")
        save_learner(learner, run.iteration_dir(0),
                     {"algo": algorithm.name, "seed": seed, "iteration": 0})
        manifest.record(run, 0)
        rows = [IterationRow.build(0, None, {}, validation, evaluation, len(d0), 0.0)]
        write_iterations(run.iterations, rows)
        tracker.iteration(rows[0])
    samples = Samples.concat([d0, dataset.samples]) if len(dataset) else d0  # D_i, in memory
    if resuming:
        states = [run.algorithm_state(i) for i in range(1, completed + 1)]
        missing = [path for path in states if not path.is_file()]
        if states and not missing:
            algorithm.restore([read_npz(path) for path in states])
        elif len(missing) < len(states):  # some, not all: a damaged run, not an older one
            raise UserInputError(f"{missing[0]}: missing, so the run cannot resume as it "
                                 "would have gone on; rerun it with --force")
        algorithm.resumed(learner, samples)
    earlier = sum(row.wall_s for row in rows)
    return _State(rows, dataset, samples, learner, validation, earlier, own_drives)


def _iterate(config: Config, algorithm: Algorithm, seed: int, run: RunDir, state: _State,
             validation_set: Samples, progress: bool, log, tracker: Tracker) -> None:
    """Algorithm 1's "for i = 1..N", one screen: plan, collect T queries, aggregate D_i,
    retrain pi_i, validate and evaluate it, commit the iteration (:func:`_commit`)."""
    loop = config.loop
    env = make_env("train", config)
    expert = Expert(env.track, config.expert)
    done = len(state.rows) - 1
    bar = progress_bar(range(done + 1, loop.iterations + 1), desc=f"{algorithm.name} s{seed}",
                       disable=not progress, initial=done, total=loop.iterations)
    for i in bar:
        began = time.perf_counter()
        own_drive = partial(drive_alone, env, state.learner, config,
                            numpy_rng(seed, "calibrate", i), loop.calibration_steps)
        weakness_on = (state.own_drives.report(state.learner)
                       if weakness_on_own_drives(algorithm) else state.validation)
        plan = algorithm.begin_iteration(i, weakness_on, own_drive, torch_rng(seed, "risk", i))
        info = algorithm.plan_log(plan)  # as prepared: a plan may follow its rollout
        charged = state.own_drives.charged(i)  # an own drive's labels, paid from T
        new, stats = collect(algorithm, plan, env, state.learner, expert,  # while k <= T
                             loop.queries_per_iteration - charged,
                             numpy_rng(seed, "collect", i), loop.max_rollout_steps)
        state.dataset.append(new, f"iteration_{i}")  # D_i = D_{i-1} + D'
        state.samples = Samples.concat([state.samples, new]) if len(new) else state.samples
        init = driver_of(state.learner) if loop.warm_start else None  # or from scratch
        state.learner = algorithm.fit(state.samples, torch_rng(seed, "fit", i), init,
                                      loop.retrain_epochs if loop.warm_start else None)
        trained_loss = fit_loss(state.learner)  # pi_i's own fit, before any detector's
        state.learner = state.own_drives.after_fit(state.learner, i)
        state.validation = validation_report(state.learner, validation_set, config.labels)
        evaluation = evaluate_closed_loop(state.learner, config, numpy_rng(seed, "eval", i),
                                          "train", keep_states=True)
        row = IterationRow.build(i, stats, info, state.validation, evaluation,
                                 len(state.samples), time.perf_counter() - began, charged,
                                 trained_loss)
        _commit(config, algorithm, seed, run, state, row, evaluation, stats, info, log,
                tracker)
        bar.set_postfix(val_l2=f"{state.validation['mean_l2']:.3f}")


def _commit(config: Config, algorithm: Algorithm, seed: int, run: RunDir, state: _State,
            row: IterationRow, evaluation: dict, stats, info: dict, log,
            tracker: Tracker) -> None:
    """Iteration ``row.iteration``'s files, its row last (the commit point of the iteration):
    pi_i's checkpoint, its evaluation states, what the algorithm keeps across iterations,
    their digests in the manifest (runs.manifest), then iterations.csv; then the tracker and
    the log."""
    i, loop = row.iteration, config.loop
    save_learner(state.learner, run.iteration_dir(i),
                 {"algo": algorithm.name, "seed": seed, "iteration": i})
    atomic_write_npz(run.eval_states(i), evaluation.pop("states"))
    kept = algorithm.iteration_state()
    if kept is not None:
        atomic_write_npz(run.algorithm_state(i), kept)
    manifest.record(run, i)  # the digests of all the above and of round i's shards
    state.rows.append(row)
    write_iterations(run.iterations, state.rows)
    tracker.iteration(row)
    log(f"iteration {i}: {stats.queries} queries in {stats.steps} steps, val l2 "
        f"{state.validation['mean_l2']:.4f}, eval l2 {evaluation['mean_l2']:.4f} {info}")
    if stats.capped:
        log(f"WARNING: iteration {i} ended on loop.max_rollout_steps "
            f"({loop.max_rollout_steps}) with {stats.queries} of "
            f"{loop.queries_per_iteration - row.detector_labels} queries spent")


def _finish(config: Config, algo: str, seed: int, run: RunDir, state: _State, start: float,
            log, tracker: Tracker) -> dict:
    """Test the pi_i of every selection rule (runs.select) on the test tracks, the one of
    ``loop.select`` on the stress tracks too; write summary.json and DONE."""
    rows = state.rows
    picks = choices(rows)
    best = rows[picks[config.loop.select]]
    tested: dict[int, dict] = {}
    for iteration in dict.fromkeys([best.iteration, *picks.values()]):
        learner = load_learner(run.iteration_dir(iteration), config)
        tested[iteration] = {
            track: evaluate_closed_loop(learner, config, numpy_rng(seed, "test", k), track)
            for k, track in enumerate(config.loop.test_tracks)}
        if iteration == best.iteration:
            stress = {track: evaluate_closed_loop(learner, config, numpy_rng(seed, "stress", k),
                                                  track, config.loop.stress_samples)
                      for k, track in enumerate(config.loop.stress_tracks)}
    run.keep_best(best.iteration)
    wall_s = state.earlier_wall_s + time.perf_counter() - start
    summary = build_summary(algo, seed, config.loop.protocol, rows, best, tested[best.iteration],
                            wall_s, stress, config.loop.select,
                            {rule: (i, tested[i]) for rule, i in picks.items()})
    write_summary(run.summary, summary, rows, run_facts(config.to_dict(), "the config"),
                  algo, seed)
    tracker.final(summary, rows[-1].iteration)
    log(f"done: best iteration {best.iteration} (loop.select={config.loop.select}; "
        f"{', '.join(f'{rule} {i}' for rule, i in picks.items())}), "
        f"test l2 {summary['test_mean_l2']}")
    if summary["capped_iterations"]:
        log(f"WARNING: iterations {summary['capped_iterations']} ended on the step cap: "
            f"{summary['queries_total']} of "
            f"{config.loop.iterations * config.loop.queries_per_iteration} queries spent")
    run.mark_done()
    return summary
