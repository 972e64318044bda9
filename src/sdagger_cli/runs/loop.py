"""One run of one algorithm for one seed: Algorithm 1's loop, shared by every algorithm.

1. the shared start (runs.shared): D0, the validation set and pi_0, the same for every
   algorithm of the seed;
2. N iterations, each aggregating T queries (D_i = D_{i-1} + D') and retraining;
3. the pi_i that ``loop.select`` picks (runs.select; the paper's: the best over the validation
   set), evaluated on the test tracks, beside the pi_i of every other rule.

Everything is written into one RunDir (runs.rundir): a row of iterations.csv is the commit
point of its iteration, and DONE is written last. A killed run resumes from its last
completed iteration with the same results, since every draw comes from a named seed stream
(runs.seeds) and what an algorithm keeps across iterations (a critic's data, say) is
saved with each iteration (Algorithm.iteration_state) and replayed on resume.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

from sdagger_cli.algorithms import get_algorithm
from sdagger_cli.algorithms.base import Algorithm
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
from sdagger_cli.learning.figures import ClosedLoopEvaluation
from sdagger_cli.learning.members import resolve_member_workers
from sdagger_cli.learning.policy import (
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
from sdagger_cli.runs.seeds import SeedStreams
from sdagger_cli.runs.select import choices
from sdagger_cli.runs.shared import shared_members, shared_start
from sdagger_cli.runs.tracker import make_tracker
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
    algorithm.check_settings()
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


class Run:
    """One run of one algorithm for one seed, as one object: its config (the machine's
    choices written in, :func:`resolve_hardware`), its algorithm, its directory (runs.rundir),
    its seed streams (runs.seeds), its log and its tracker; and, while it runs, where the loop
    stands (the rows so far, D_i, pi_i and its validation report).

    Building it checks everything (:func:`preflight`, then the run directory against
    ``resume`` and ``force``) and writes nothing; :meth:`execute` runs it. torch trains on
    ``train.threads`` threads."""

    def __init__(self, config: Config, seed: int, results: Path, resume: bool = False,
                 force: bool = False):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UserInputError(f"--seed must be a non-negative integer, got {seed!r}")
        self.config = resolve_hardware(with_seed(config, seed))
        self.algorithm = preflight(self.config)
        self.seed, self.results = seed, Path(results)
        self.dir = RunDir.of(self.results, self.algorithm.name, seed)
        self.dir.check(resume, force)
        self.resume, self.force = resume, force
        self.streams = SeedStreams(seed)
        self.rows: list[IterationRow] = []
        self.earlier_wall_s = 0.0

    def execute(self, progress: bool = True) -> dict:
        """Run it to the end (or resume it there); returns summary.json's contents."""
        with self.dir.exclusive(), torch_threads(self.config.train.threads):
            return self._run(progress)

    def _run(self, progress: bool) -> dict:
        if self.resume and self._finished_as_configured():
            return json.loads(self.dir.summary.read_text())
        unverified = self._verify_for_resume()
        self.dir.prepare(self.force)
        save_config(self.config, self.dir.config)
        with open(self.dir.log, "a") as self._log_file:
            self.log(f"host: {describe_host(resolve_device(self.config.train.device))}")
            if unverified:
                self.log(unverified)
            began = time.perf_counter()
            self.shared = shared_start(self.config, self.seed, self.results, log=self.log)
            self.tracker = make_tracker(self.config.logger, self.dir.path)
            try:
                self._start()
                self.aggregate(progress)
                return self._finish(began)
            finally:
                self.tracker.close()

    def log(self, message: str) -> None:
        """One line of the run's log, time-stamped; a full disk's error names the log."""
        try:
            self._log_file.write(f"{time.strftime(LOG_STAMP)} {message}\n")
            self._log_file.flush()
        except OSError as error:
            place(error, self.dir.log)
            raise

    def aggregate(self, progress: bool) -> None:
        """Algorithm 1's "for i = 1..N": the algorithm's plan (its c_i), the rollout of T
        queries into D', D_i = D_{i-1} + D', pi_i = argmin l_supervised(pi, pi*, D_i)
        (Eq. primary), its validation and closed-loop evaluation, the row (:meth:`_commit`)."""
        loop, algorithm, streams = self.config.loop, self.algorithm, self.streams
        env = make_env(TRAIN_TRACK, self.config)
        expert = Expert(env.track, self.config.expert)
        done = len(self.rows) - 1
        bar = progress_bar(range(done + 1, loop.iterations + 1), initial=done,
                           desc=f"{algorithm.name} s{self.seed}", disable=not progress,
                           total=loop.iterations)
        for i in bar:
            began = time.perf_counter()
            solo_drive = partial(drive_alone, env, self.learner, self.config,
                                 streams.numpy("calibrate", i), loop.calibration_steps)
            report = algorithm.planning_report(self.learner, self.validation)
            plan = algorithm.begin_iteration(i, report, solo_drive, streams.torch("risk", i))
            info = algorithm.plan_log(plan)  # as prepared: a plan may follow its rollout
            charged = algorithm.labels_charged(i)  # labels spent before the rollout, of T
            new, stats = collect(algorithm, plan, env, self.learner, expert,  # while k <= T
                                 loop.queries_per_iteration - charged,
                                 streams.numpy("collect", i), loop.max_rollout_steps)
            self.dataset.append(new, f"iteration_{i}")  # D_i = D_{i-1} + D'
            self.samples = Samples.concat([self.samples, new]) if len(new) else self.samples
            fitted = self._retrain(i)
            evaluation = evaluate_closed_loop(self.learner, self.config,
                                              streams.numpy("eval", i), TRAIN_TRACK,
                                              keep_states=True)
            row = IterationRow.build(i, stats, info, self.validation, evaluation,
                                     len(self.samples), time.perf_counter() - began, charged,
                                     fitted)
            self._commit(row, evaluation, stats, info)
            bar.set_postfix(val_l2=f"{self.validation['mean_l2']:.3f}")

    def _retrain(self, i: int) -> float | None:
        """pi_i on D_i, warm-started from pi_{i-1} (``loop.warm_start``) or from scratch, then
        what the algorithm does after a fit, and its validation report; returns pi_i's own
        training loss (before the algorithm's step after it)."""
        loop = self.config.loop
        init = driver_of(self.learner) if loop.warm_start else None
        self.learner = self.algorithm.fit(self.samples, self.streams.torch("fit", i), init,
                                          loop.retrain_epochs if loop.warm_start else None)
        trained_loss = fit_loss(self.learner)
        self.learner = self.algorithm.after_fit(self.learner, i)
        self.validation = validation_report(self.learner, self.shared.validation_set,
                                            self.config.labels)
        return trained_loss

    def _finished_as_configured(self) -> bool:
        """On resume: whether the run is finished under this very config. A finished run may
        be resumed with another ``loop.select`` only (:meth:`_unfinish_to_reselect`); any
        other difference from its config.yaml is refused."""
        self._reselect = (self.dir.finished
                          and changed_keys(self.config, self.dir.config) == ["loop.select"])
        if self._reselect:
            return False
        check_same_config(self.config, self.dir.config)
        return self.dir.finished

    def _verify_for_resume(self) -> str | None:
        """On resume, before anything is written: every file the resume reads, against its
        digest (runs.manifest); returns the verification's log line, if any."""
        if not self.resume:
            return None
        unverified = None
        if self.dir.iterations.exists():
            unverified = manifest.verify(self.dir, len(read_iterations(self.dir.iterations)) - 1)
        if self._reselect:
            self._unfinish_to_reselect()
        return unverified

    def _unfinish_to_reselect(self) -> None:
        """A finished run resumed with another ``loop.select`` only: selection is a choice among
        the checkpoints made (runs.select), so the run is reopened (DONE removed first, then
        config.yaml takes the new rule) and its resume, finding every iteration done, tests and
        records again exactly as a run made with the new rule would, wall_s aside."""
        with open(self.dir.log, "a") as log_file:
            log_file.write(f"{time.strftime(LOG_STAMP)} reselecting with loop.select="
                           f"{self.config.loop.select}\n")
        self.dir.done.unlink()
        save_config(self.config, self.dir.config)

    def _start(self) -> None:
        """Resume after the last completed iteration, or write row 0 for the initial learner."""
        run, config, algorithm, shared = self.dir, self.config, self.algorithm, self.shared
        self.rows = read_iterations(run.iterations) if run.iterations.exists() else []
        completed = max(len(self.rows) - 1, 0)
        self.dataset = Dataset(run.data, completed)  # a killed round's shard is dropped unread
        self.dataset.truncate(completed)
        algorithm.start_run(run.algorithm_data, self.streams, len(self.rows))
        resuming = bool(self.rows)
        if resuming:
            self.learner = load_learner(run.iteration_dir(completed), config)
            self.validation = validation_report(self.learner, shared.validation_set,
                                                config.labels)
            self.log(f"resuming after iteration {completed}")
        else:
            self.log("the initial learner: pi_0, or what the algorithm builds from it and D0")
            self._initial_row()
        d0 = shared.d0
        self.samples = Samples.concat([d0, self.dataset.samples]) if len(self.dataset) else d0
        if resuming:
            self._restore(completed)
        self.earlier_wall_s = sum(row.wall_s for row in self.rows)

    def _initial_row(self) -> None:
        """Row 0: the algorithm's initial learner (pi_0 itself, or what it builds from pi_0
        and D0), its validation report and closed-loop evaluation, and its checkpoint."""
        config, shared, streams = self.config, self.shared, self.streams
        learner = self.algorithm.initial_learner(
            shared.pi0, shared.d0, streams.torch("init"),
            partial(shared_members, config, self.seed, self.results, shared.d0))
        self.learner = self.algorithm.after_fit(learner, 0)
        pi0 = self.learner is shared.pi0
        self.validation = (shared.pi0_validation if pi0 else validation_report(
            self.learner, shared.validation_set, config.labels))
        evaluation = shared.pi0_evaluation if pi0 else evaluate_closed_loop(
            self.learner, config, streams.numpy("eval0"), TRAIN_TRACK)
        self._save_learner(0)
        manifest.record(self.dir, 0)
        self.rows = [IterationRow.build(0, None, {}, self.validation, evaluation,
                                        len(shared.d0), 0.0)]
        write_iterations(self.dir.iterations, self.rows)
        self.tracker.iteration(self.rows[0])

    def _restore(self, completed: int) -> None:
        """On resume: what the algorithm keeps across iterations, replayed from each
        iteration's saved state (refused when only some are there: a damaged run)."""
        states = [self.dir.algorithm_state(i) for i in range(1, completed + 1)]
        missing = [path for path in states if not path.is_file()]
        if states and not missing:
            self.algorithm.restore([read_npz(path) for path in states])
        elif len(missing) < len(states):
            raise UserInputError(f"{missing[0]}: missing, so the run cannot resume as it "
                                 "would have gone on; rerun it with --force")
        self.algorithm.resumed(self.learner, self.samples)

    def _save_learner(self, iteration: int) -> None:
        save_learner(self.learner, self.dir.iteration_dir(iteration),
                     {"algo": self.algorithm.name, "seed": self.seed, "iteration": iteration})

    def _commit(self, row: IterationRow, evaluation: ClosedLoopEvaluation, stats,
                info: dict) -> None:
        """Iteration ``row.iteration``'s files, its row last (the commit point of the
        iteration): pi_i's checkpoint, its evaluation states, what the algorithm keeps
        across iterations, their digests in the manifest (runs.manifest), then iterations.csv;
        then the tracker and the log."""
        i, loop, run = row.iteration, self.config.loop, self.dir
        self._save_learner(i)
        atomic_write_npz(run.eval_states(i), evaluation.states)
        kept = self.algorithm.iteration_state()
        if kept is not None:
            atomic_write_npz(run.algorithm_state(i), kept)
        manifest.record(run, i)  # the digests of all the above and of round i's shards
        self.rows.append(row)
        write_iterations(run.iterations, self.rows)
        self.tracker.iteration(row)
        self.log(f"iteration {i}: {stats.queries} queries in {stats.steps} steps, val l2 "
                 f"{self.validation['mean_l2']:.4f}, eval l2 {evaluation.mean_l2:.4f} {info}")
        if stats.capped:
            self.log(f"WARNING: iteration {i} ended on loop.max_rollout_steps "
                     f"({loop.max_rollout_steps}) with {stats.queries} of "
                     f"{loop.queries_per_iteration - self.algorithm.labels_charged(i)} queries "
                     "spent")

    def _finish(self, began: float) -> dict:
        """Test the pi_i of every selection rule (runs.select) on the test tracks, the one of
        ``loop.select`` on the stress tracks too; write summary.json and DONE."""
        config, rows, streams = self.config, self.rows, self.streams
        picks = choices(rows)
        best = rows[picks[config.loop.select]]
        tested: dict[int, dict[str, ClosedLoopEvaluation]] = {}
        for iteration in dict.fromkeys([best.iteration, *picks.values()]):
            learner = load_learner(self.dir.iteration_dir(iteration), config)
            tested[iteration] = {
                track: evaluate_closed_loop(learner, config, streams.numpy("test", k), track)
                for k, track in enumerate(config.loop.test_tracks)}
            if iteration == best.iteration:
                stress = {track: evaluate_closed_loop(learner, config, streams.numpy("stress", k),
                                                      track, config.loop.stress_samples)
                          for k, track in enumerate(config.loop.stress_tracks)}
        self.dir.keep_best(best.iteration)
        wall_s = self.earlier_wall_s + time.perf_counter() - began
        algo = self.algorithm.name
        summary = build_summary(algo, self.seed, config.loop.protocol, rows, best,
                                tested[best.iteration], wall_s, stress, config.loop.select,
                                {rule: (i, tested[i]) for rule, i in picks.items()})
        write_summary(self.dir.summary, summary, rows,
                      run_facts(config.to_dict(), "the config"), algo, self.seed)
        self.tracker.final(summary, rows[-1].iteration)
        self.log(f"done: best iteration {best.iteration} (loop.select={config.loop.select}; "
                 f"{', '.join(f'{rule} {i}' for rule, i in picks.items())}), "
                 f"test l2 {summary['test_mean_l2']}")
        if summary["capped_iterations"]:
            self.log(f"WARNING: iterations {summary['capped_iterations']} ended on the step "
                     f"cap: {summary['queries_total']} of "
                     f"{config.loop.iterations * config.loop.queries_per_iteration} queries "
                     "spent")
        self.dir.mark_done()
        return summary
