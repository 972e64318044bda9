"""Algorithm 1's loop on the smoke preset: run directory, budget totals, the shared start,
no silent overwrite, determinism, resume after SIGKILL, and compare on both executors.

The expensive runs are shared: one compare of all algorithms (local executor, 2 workers) is
the reference grid most tests read.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from conftest import HANG_GUARD_S
from sdagger_cli.algorithms import available
from sdagger_cli.algorithms.detector import own_drive_params
from sdagger_cli.config.load import load_config
from sdagger_cli.data.store import Dataset
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.learning.checkpoint import load_checkpoint
from sdagger_cli.runs.grid import compare
from sdagger_cli.runs.loop import Run, build_algorithm
from sdagger_cli.runs.records import columns, summary_metrics
from sdagger_cli.runs.rundir import RunDir, SharedDir
from sdagger_cli.runs.seeds import torch_rng
from sdagger_cli.runs.shared import shared_key, shared_members

ALGOS = available()
SMOKE = ["experiment=smoke"]
T = 16  # conf/experiment/smoke.yaml: loop.queries_per_iteration
N = 2  # loop.iterations
D0 = 240  # data.d0_samples
SUMMARY_KEYS = {"algo", "seed", "queries_total", "queries_per_iteration", "test_mean_l2",
                "best_iteration", "wall_s"}


def config(algo: str, *overrides: str):
    return load_config([*SMOKE, *overrides], algo=algo)


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def without_wall(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def copy_shared(source: Path, target: Path) -> None:
    """Reuse a results folder's shared start (D0, validation set, pi_0): it is a function of
    the seed and configuration alone, so copying it only saves the time to recompute it."""
    shutil.copytree(source / "_shared", target / "_shared")


def copy_runs(source: Path, target: Path, *algos: str) -> None:
    """The shared start and the seed-0 runs of ``algos`` (not the whole grid: it is large)."""
    copy_shared(source, target)
    for algo in algos:
        shutil.copytree(RunDir.of(source, algo, 0).path, RunDir.of(target, algo, 0).path)


@pytest.fixture
def grid(smoke_grid) -> Path:
    """Every algorithm, seed 0, on the smoke preset, through compare's local executor (the
    CLI's, conftest.smoke_grid)."""
    assert smoke_grid["compare"].returncode == 0, smoke_grid["compare"].stderr
    results = smoke_grid["results"]
    assert sorted(run.name for run in results.iterdir() if (run / "seed_0").is_dir()) \
        == sorted(ALGOS)
    return results


# ------------------------------------------------------------------------ one run


@pytest.mark.parametrize("algo", ALGOS)
def test_run_directory_layout(grid, algo):
    run = RunDir.of(grid, algo, 0).path
    for name in ("config.yaml", "iterations.csv", "summary.json", "DONE", "log.txt"):
        assert (run / name).is_file(), name
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["loop"]["algo"] == algo and saved["experiment"] == "smoke"
    assert saved["loop"]["queries_per_iteration"] == T
    first = (run / "log.txt").read_text().splitlines()[0]  # the machine its floats come from
    capability = torch.backends.cpu.get_cpu_capability()
    assert first[20:].startswith("host: ") and f"torch {torch.__version__}, CPU capability " \
        f"{capability}, {saved['train']['threads']} thread(s)" in first, first
    from sdagger_cli.learning.precision import cpu_flags

    if cpu_flags():  # x86 Linux: the model says whether the CPU has AMX
        assert ("(AMX); torch" if "amx_tile" in cpu_flags() else "(no AMX); torch") in first
    rows = read_rows(run / "iterations.csv")
    assert list(rows[0]) == columns()
    assert [int(r["iteration"]) for r in rows] == list(range(N + 1))
    for i in range(N + 1):
        assert list((run / f"iter_{i:03d}").glob("policy_*.pt"))
    ensembles = ("ensembledagger", "thriftydagger", "bc_x5", "dagger_x5")
    members = 3 if algo in ensembles else 1  # smoke's algo_presets
    assert len(list((run / "iter_000").glob("policy_*.pt"))) == members
    data = json.loads((run / "data" / "index.json").read_text())
    assert [s["tag"] for s in data["shards"]] == [f"iteration_{i}" for i in range(1, N + 1)]
    assert [s["samples"] for s in data["shards"]] == [int(r["queries"]) for r in rows[1:]]


@pytest.mark.parametrize("algo", ALGOS)
def test_summary_contents(grid, algo):
    run = RunDir.of(grid, algo, 0).path
    result = summary(run)
    assert SUMMARY_KEYS <= set(result)
    assert result["algo"] == algo and result["seed"] == 0
    rows = read_rows(run / "iterations.csv")
    queries = [spent(r) for r in rows[1:]]  # the labels of each round's budget
    assert result["queries_per_iteration"] == queries
    assert result["queries_total"] == sum(queries)
    assert set(result["test_mean_l2"]) == {"test1"}
    assert all(isinstance(v, float) for v in result["test_mean_l2"].values())
    best = min(rows, key=lambda r: (float(r["val_mean_l2"]), int(r["iteration"])))
    assert result["best_iteration"] == int(best["iteration"])
    assert result["expert_calls_total"] == sum(int(r["expert_calls"]) for r in rows[1:])
    assert result["handovers_total"] == sum(int(r["handovers"]) for r in rows[1:])
    assert result["wall_s"] > 0


@pytest.mark.parametrize("algo", ALGOS)
def test_done_is_written_last(grid, algo):
    run = RunDir.of(grid, algo, 0).path
    done = (run / "DONE").stat().st_mtime_ns
    # (the log's last line, "done: ...", may follow it)
    others = [p for p in run.rglob("*") if p.is_file() and p.name not in ("DONE", "log.txt")]
    assert others and all(p.stat().st_mtime_ns <= done for p in others)


@pytest.mark.parametrize("algo", ALGOS)
def test_budget_is_exact_or_the_iteration_says_it_was_capped(grid, algo):
    """Every iteration spends exactly T queries, or ends on the step cap and is logged as
    capped in iterations.csv, summary.json and log.txt: equal budgets never fail silently."""
    run = RunDir.of(grid, algo, 0).path
    result = summary(run)
    rows = read_rows(run / "iterations.csv")[1:]
    short = [int(r["iteration"]) for r in rows if spent(r) != T]
    assert [int(r["iteration"]) for r in rows if r["capped"] == "1"] == short
    assert result["capped_iterations"] == short and result["budget_spent"] is (not short)
    assert result["protocol"] == "paper"
    log = (run / "log.txt").read_text()
    for iteration in short:
        assert f"WARNING: iteration {iteration} ended on loop.max_rollout_steps" in log
    if algo in ("dagger", "bc"):  # they label every state they visit: never capped
        assert result["queries_per_iteration"] == [T] * N


def spent(row: dict) -> int:
    """A round's expert labels of its budget T: its queries and its detector's own-drive
    labels (algorithms.detector; SafeDAgger's and Selective's by default)."""
    return int(row["queries"]) + int(row["detector_labels"])


@pytest.mark.parametrize("algo", ALGOS)
def test_queries_per_iteration_within_budget_and_counted_by_class(grid, algo):
    rows = read_rows(RunDir.of(grid, algo, 0).path / "iterations.csv")
    assert int(rows[0]["queries"]) == 0 and int(rows[0]["dataset_size"]) == D0
    own_drive = own_drive_params(build_algorithm(config(algo)))
    charged = own_drive.detector_labels if own_drive else 0
    assert int(rows[0]["detector_labels"]) == 0
    size = D0
    for row in rows[1:]:
        queries = int(row["queries"])
        assert int(row["detector_labels"]) == charged
        assert 0 <= queries <= T - charged
        assert sum(int(row[f"queries_{c}"]) for c in CLASS_NAMES) == queries
        assert sum(int(row[f"queries_true_{c}"]) for c in CLASS_NAMES) == queries
        size += queries  # one front-camera sample per query (loop.query_cameras)
        assert int(row["dataset_size"]) == size
        assert int(row["rollout_steps"]) <= config(algo).loop.max_rollout_steps
        if algo == "dagger":  # every visited state is labelled
            assert int(row["rollout_steps"]) == queries
        if algo != "bc" and queries < T - charged:  # stopped by the step cap, not the budget
            assert int(row["rollout_steps"]) == config(algo).loop.max_rollout_steps


def test_algorithm_specific_columns(grid):
    selective = read_rows(RunDir.of(grid, "selective", 0).path / "iterations.csv")
    for row in selective[1:]:
        assert len(row["dominant"].split(";")) == 2
        assert set(row["dominant"].split(";")) <= set(CLASS_NAMES[1:])
    dagger = read_rows(RunDir.of(grid, "dagger", 0).path / "iterations.csv")
    assert [r["beta"] for r in dagger[1:]] == ["0.5", "0.0"]  # linear: 1 - i/N
    for algo in ("bc", "safedagger", "ensembledagger"):
        rows = read_rows(RunDir.of(grid, algo, 0).path / "iterations.csv")
        assert all(r["dominant"] == r["beta"] == "" for r in rows)
    for algo in ("safedagger", "ensembledagger", "selective"):  # calibrated each iteration
        rows = read_rows(RunDir.of(grid, algo, 0).path / "iterations.csv")
        assert rows[0]["threshold"] == ""
        assert all(float(r["threshold"]) >= 0 for r in rows[1:])
    bc = read_rows(RunDir.of(grid, "bc", 0).path / "iterations.csv")
    assert all(int(r["expert_calls"]) == int(r["handovers"]) == 0 for r in bc)
    lazy = read_rows(RunDir.of(grid, "lazydagger", 0).path / "iterations.csv")
    assert [(r["threshold"], r["handback_threshold"]) for r in lazy[1:]] == [("0.5", "0.25")] * N
    thrifty = read_rows(RunDir.of(grid, "thriftydagger", 0).path / "iterations.csv")
    assert all(int(r["risk_failures"]) >= 0 and float(r["handback_threshold"]) > 0
               for r in thrifty[1:])
    hg = read_rows(RunDir.of(grid, "hgdagger", 0).path / "iterations.csv")
    assert all(r["threshold"] == r["risk_failures"] == "" for r in hg)
    for algo in ALGOS:
        rows = read_rows(RunDir.of(grid, algo, 0).path / "iterations.csv")
        if algo not in ("lazydagger", "thriftydagger"):
            assert all(r["handback_threshold"] == r["risk_threshold"] == "" for r in rows)
        assert rows[0]["fit_loss"] == ""  # pi_0 comes from the shared start, not fitted here
        assert all(0 < float(r["fit_loss"]) < 10 for r in rows[1:]), algo


def test_all_algorithms_share_d0_and_pi0(grid):
    shared = [p for p in (grid / "_shared").iterdir() if p.is_dir()]
    assert len(shared) == 1  # one shared start for every algorithm
    assert (shared[0] / "seed_0" / "DONE").is_file()
    first = {algo: read_rows(RunDir.of(grid, algo, 0).path / "iterations.csv")[0]
             for algo in ALGOS}
    pi0 = ("selective", "safedagger", "dagger", "bc", "hgdagger", "lazydagger")
    for column in ("val_mean_l2", "eval_mean_l2", "weakness_HL", "val_l2_safe"):
        assert len({first[a][column] for a in pi0}) == 1, column
        # the ensembles and their controls start alike: pi_0 and the shared start's members
        assert len({first[a][column] for a in ("ensembledagger", "thriftydagger", "bc_x5",
                                               "dagger_x5")}) == 1, column
    pi0_json = json.loads((shared[0] / "seed_0" / "pi0.json").read_text())
    assert float(first["bc"]["val_mean_l2"]) == pytest.approx(
        pi0_json["validation"]["mean_l2"], abs=1e-6)
    for algo in ALGOS:
        assert int(first[algo]["dataset_size"]) == D0
    # the ensemble's member 0 is pi_0 itself
    member = load_checkpoint(RunDir.of(grid, "ensembledagger", 0).path / "iter_000" / "policy_0.pt",
                             "cpu")
    pi0 = load_checkpoint(shared[0] / "seed_0" / "pi0.pt", "cpu")
    a, b = member.model.state_dict(), pi0.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


# ------------------------------------------------------------------------ overwrite rules


def test_existing_run_dir_needs_resume_or_force(grid):
    run = RunDir.of(grid, "bc", 0).path
    before = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    with pytest.raises(UserInputError, match="--resume.*--force") as error:
        Run(config("bc"), 0, grid).execute(progress=False)
    assert "finished" in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(UserInputError, match="not both"):
        Run(config("bc"), 0, grid, resume=True, force=True).execute(progress=False)
    after = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    assert after == before  # nothing touched


def test_unfinished_run_dir_is_not_overwritten_either(tmp_path):
    run = RunDir.of(tmp_path, "dagger", 0).path
    run.mkdir(parents=True)
    (run / "iterations.csv").write_text("partial\n")
    with pytest.raises(UserInputError, match="unfinished"):
        Run(config("dagger"), 0, tmp_path).execute(progress=False)
    assert (run / "iterations.csv").read_text() == "partial\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["dagger", "iterations.csv",
                                                           "seed_0"]


def test_resume_of_a_done_run_returns_its_summary(grid):
    run = RunDir.of(grid, "selective", 0).path
    done = (run / "DONE").stat().st_mtime_ns
    assert Run(config("selective"), 0, grid, resume=True).execute(progress=False) == summary(run)
    assert (run / "DONE").stat().st_mtime_ns == done


def test_force_restarts_a_finished_run(grid, tmp_path):
    results = tmp_path / "smoke"
    copy_runs(grid, results, "bc")
    run = RunDir.of(results, "bc", 0).path
    (run / "stale.txt").write_text("from an earlier run")
    before = (run / "DONE").stat().st_mtime_ns
    result = Run(config("bc"), 0, results, force=True).execute(progress=False)
    assert not (run / "stale.txt").exists()
    assert (run / "DONE").stat().st_mtime_ns > before
    assert summary_metrics(result) == summary_metrics(summary(RunDir.of(grid, "bc", 0).path))


def test_a_capped_iteration_is_logged_loudly(grid, tmp_path):
    """A classifier that never says unsafe (threshold 0.999) spends nothing: every iteration
    ends on the step cap, and iterations.csv, summary.json and log.txt all say so."""
    results = tmp_path / "smoke"
    copy_shared(grid, results)
    result = Run(config("safedagger", "algo.unsafe_threshold=0.999",
                        "loop.max_rollout_steps=40"), 0, results).execute(progress=False)
    run = RunDir.of(results, "safedagger", 0).path
    rows = read_rows(run / "iterations.csv")[1:]
    assert [r["capped"] for r in rows] == ["1"] * N
    assert [int(r["rollout_steps"]) for r in rows] == [40] * N
    assert result["capped_iterations"] == list(range(1, N + 1))
    assert result["budget_spent"] is False
    log = (run / "log.txt").read_text()
    assert f"WARNING: iterations {list(range(1, N + 1))} ended on the step cap" in log


@pytest.mark.parametrize("algo", ["selective", "ensembledagger"])
def test_each_iteration_keeps_its_evaluation_states(grid, algo):
    """iter_<i>/eval_states.npz: pi_i's closed-loop states on the train track, one per
    evaluation sample, whose unsafe share is the row's eval_unsafe_share."""
    run = RunDir.of(grid, algo, 0).path
    samples = config(algo).eval.samples
    for row in read_rows(run / "iterations.csv")[1:]:
        with np.load(run / f"iter_{int(row['iteration']):03d}" / "eval_states.npz") as states:
            assert {k: states[k].shape for k in ("x", "y", "l2", "unsafe")} == {
                k: (samples,) for k in ("x", "y", "l2", "unsafe")}
            assert float(states["unsafe"].mean()) == pytest.approx(
                float(row["eval_unsafe_share"]), abs=1e-6)
            np.testing.assert_array_equal(states["unsafe"], states["l2"] > 0.5)


# ------------------------------------------------------------------------ determinism


def test_same_seed_same_results(grid, tmp_path):
    """A fresh results folder (its own shared start) in this process versus the grid's
    compare worker: identical CSVs but for wall_s, identical summary metrics."""
    results = tmp_path / "smoke"
    for algo in ("selective", "dagger"):
        fresh = Run(config(algo), 0, results).execute(progress=False)
        reference = RunDir.of(grid, algo, 0).path
        assert summary_metrics(fresh) == summary_metrics(summary(reference))
        assert without_wall(read_rows(RunDir.of(results, algo, 0).path / "iterations.csv")) == \
            without_wall(read_rows(reference / "iterations.csv"))
    shared_fresh = next(p for p in (results / "_shared").iterdir() if p.is_dir())
    shared_grid = next(p for p in (grid / "_shared").iterdir() if p.is_dir())
    assert shared_fresh.name == shared_grid.name
    assert untimed(json.loads((shared_fresh / "seed_0" / "pi0.json").read_text())) == \
        untimed(json.loads((shared_grid / "seed_0" / "pi0.json").read_text()))


def untimed(value):
    """A JSON value without its timing entries (wall_s at any depth)."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k != "wall_s"}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def test_other_seed_other_results(grid, tmp_path):
    results = tmp_path / "smoke"
    copy_shared(grid, results)
    other = Run(config("bc"), 1, results).execute(progress=False)
    assert (results / "_shared").is_dir()
    assert len(list((results / "_shared").glob("*/seed_1/DONE"))) == 1
    assert summary_metrics(other) != summary_metrics(summary(RunDir.of(grid, "bc", 0).path))


# ------------------------------------------------------------------------ resume after a kill

def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sdagger_cli", *args]


def cli_env() -> dict:
    # one torch thread, as in this process and in compare's workers (conftest.py)
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@pytest.fixture
def uninterrupted(grid) -> Path:
    """The reference: the smoke grid's own Selective run (N = 2 iterations), never
    interrupted; each test kills a run of the same config and resumes it."""
    return RunDir.of(grid, "selective", 0).path


def kill_when(base: Path, ready, timeout: float = HANG_GUARD_S,
              algo: str = "selective") -> subprocess.Popen:
    """Start ``sdagger run`` (the smoke grid's config), SIGKILL it as soon as ``ready()``
    holds."""
    process = subprocess.Popen(
        cli("run", "--algo", algo, "--results", str(base), *SMOKE),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=cli_env(),
    )
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            if process.poll() is not None:
                pytest.fail(f"run ended before the kill: {process.stderr.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail("timed out waiting for the moment to kill")
            time.sleep(0.01)
        os.kill(process.pid, signal.SIGKILL)
    finally:
        process.wait(30)
        process.stderr.close()
    assert process.returncode == -signal.SIGKILL
    return process


def resume_and_compare(base: Path, reference: Path, via_cli: bool,
                       algo: str = "selective") -> None:
    results = base / "smoke"
    run = RunDir.of(results, algo, 0).path
    killed_config = config(algo)
    assert not (run / "DONE").exists()
    with pytest.raises(UserInputError, match="unfinished"):  # no silent overwrite after a kill
        Run(killed_config, 0, results).execute(progress=False)
    if via_cli:
        done = subprocess.run(
            cli("run", "--algo", algo, "--results", str(base), "--resume", *SMOKE),
            capture_output=True, text=True, env=cli_env(),
        )
        assert done.returncode == 0, done.stderr
    else:
        Run(killed_config, 0, results, resume=True).execute(progress=False)
    assert (run / "DONE").is_file()
    assert summary_metrics(summary(run)) == summary_metrics(summary(reference))
    assert without_wall(read_rows(run / "iterations.csv")) == \
        without_wall(read_rows(reference / "iterations.csv"))
    shards = json.loads((run / "data" / "index.json").read_text())["shards"]
    rounds = killed_config.loop.iterations
    assert len(shards) == rounds and len(list((run / "data").glob("*.npz"))) == rounds


def data_rows(path: Path) -> int:
    try:
        return max(len(path.read_text().splitlines()) - 1, 0)
    except FileNotFoundError:
        return 0


def test_resume_after_sigkill_mid_iterations(grid, uninterrupted, tmp_path):
    base = tmp_path / "killed"
    copy_shared(grid, base / "smoke")
    csv_path = RunDir.of(base / "smoke", "selective", 0).path / "iterations.csv"
    kill_when(base, lambda: data_rows(csv_path) >= 2)  # iterations 0 and 1 done, 2 running
    assert 2 <= data_rows(csv_path) <= 3
    resume_and_compare(base, uninterrupted, via_cli=True)


def test_a_sigkilled_thriftydagger_run_resumes_to_the_uninterrupted_numbers(grid, tmp_path):
    """ThriftyDAgger keeps Q_risk's data across iterations; each iteration saves what it added
    (Algorithm.iteration_state), so a run killed after iteration 1 resumes to the uninterrupted
    run's rows and summary, bit for bit (without the replay its Q_risk would learn from less).
    The reference is the smoke grid's own run: killed during iteration 2, the resumed run must
    replay iteration 1's state."""
    reference = RunDir.of(grid, "thriftydagger", 0).path
    states = sorted(p.name for p in (reference / "algorithm_state").iterdir())
    assert states == ["iter_001.npz", "iter_002.npz"]
    base = tmp_path / "killed"
    copy_shared(grid, base / "smoke")
    csv_path = RunDir.of(base / "smoke", "thriftydagger", 0).path / "iterations.csv"
    kill_when(base, lambda: data_rows(csv_path) >= 2, algo="thriftydagger")
    assert 2 <= data_rows(csv_path) <= 3
    resume_and_compare(base, reference, via_cli=True, algo="thriftydagger")


def test_resume_after_sigkill_during_the_shared_start(uninterrupted, tmp_path):
    base = tmp_path / "killed"
    base.mkdir()
    shared = base / "smoke" / "_shared"
    # D0 is on disk; the validation set or pi_0 is being made
    kill_when(base, lambda: any(shared.glob("*/seed_0/d0/index.json")))
    assert not any(shared.glob("*/seed_0/DONE"))
    assert data_rows(RunDir.of(base / "smoke", "selective", 0).path / "iterations.csv") == 0
    resume_and_compare(base, uninterrupted, via_cli=False)


# ------------------------------------------------------------------------ compare


def done_mtimes(results: Path, algos) -> dict:
    return {a: (RunDir.of(results, a, 0).path / "DONE").stat().st_mtime_ns for a in algos}


def test_compare_plans_seed_by_seed_the_costliest_algorithm_first(tmp_path):
    """The ensembles train K policies per iteration (ThriftyDAgger a risk critic too): started
    first, they do not finish last alone while the other workers idle. Seed by seed, so that a
    long study has each seed's records complete (to commit) before the next seed's."""
    from sdagger_cli.runs.grid import plan

    jobs = plan(ALGOS, [0, 1], SMOKE, tmp_path, workers=2)
    fives = ("thriftydagger", "ensembledagger", "bc_x5", "dagger_x5")  # 6, 5, 5, 5 networks
    singles = [a for a in ALGOS if a not in fives]
    per_seed = [*fives, *singles]  # the costliest first, then in the registry's order
    assert [(j.algo, j.seed) for j in jobs] == [(a, s) for s in (0, 1) for a in per_seed]
    assert not any(tmp_path.iterdir())  # planning writes nothing


def test_train_threads_pins_the_thread_count_of_run_and_compare(tmp_path, monkeypatch):
    """train.threads: the same torch thread count (so the same bits) for `run` and for every
    `compare` job, by default 1 whatever the machine's cores and --workers."""
    import sdagger_cli.runs.loop as experiment
    from sdagger_cli.runs.grid import plan

    assert {j.threads for j in plan(["bc"], [0], [*SMOKE, "train.threads=3"], tmp_path, 2)} == {3}
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert {j.threads for w in (1, 2, 8) for j in plan(["bc"], [0], SMOKE, tmp_path, w)} == {1}
    seen = []
    monkeypatch.setattr(experiment.Run, "_run",
                        lambda *args: seen.append(torch.get_num_threads()) or {})
    torch.set_num_threads(2)
    try:
        Run(config("bc", "train.threads=3"), 0, tmp_path).execute()
        Run(config("bc"), 1, tmp_path).execute()
        assert seen == [3, 1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_compare_refuses_finished_runs_made_with_another_config(grid, tmp_path):
    """A rerun skips done jobs only when they were made with the same config; otherwise it
    stops before running anything and says which setting differs."""
    results = tmp_path / "smoke"
    copy_runs(grid, results, "bc")
    before = done_mtimes(results, ["bc"])
    with pytest.raises(UserInputError, match=r"loop.retrain_epochs: 1 -> 2.*another --results"):
        compare(["bc"], 1, [*SMOKE, "loop.retrain_epochs=2"], results, workers=1,
                progress=False)
    assert done_mtimes(results, ["bc"]) == before


def test_compare_local_rerun_skips_done_jobs(grid):
    before = done_mtimes(grid, ALGOS)
    lines = []
    outcome = compare(["bc", "dagger"], 1, SMOKE, grid, executor="local", workers=2,
                      progress=False, log=lines.append)
    assert outcome.summaries == [] and [job.name for job in outcome.finished] == \
        ["bc/seed_0", "dagger/seed_0"]
    assert lines == ["skipped 2 finished job(s): bc/seed_0, dagger/seed_0"]
    assert compare(ALGOS, 1, SMOKE, grid, executor="local", workers=1,
                   progress=False).summaries == []
    assert done_mtimes(grid, ALGOS) == before


def test_compare_local_runs_only_what_is_missing(grid, tmp_path):
    results = tmp_path / "smoke"
    copy_runs(grid, results, "dagger")
    before = done_mtimes(results, ["dagger"])
    # workers=2: jobs in worker processes with one torch thread each, as in the grid (training
    # results depend on torch's thread count in the last digits)
    done = compare(["bc", "dagger"], 1, SMOKE, results, executor="local", workers=2,
                   progress=False).summaries
    assert [s["algo"] for s in done] == ["bc"]
    assert done_mtimes(results, ["dagger"]) == before
    assert summary_metrics(done[0]) == summary_metrics(summary(RunDir.of(grid, "bc", 0).path))


def test_compare_ray_local_instance(grid, tmp_path):
    """Ray on a local instance it starts: runs what is not done (dagger), skips what is (bc),
    with the local executor's numbers."""
    ray = pytest.importorskip("ray")
    results = tmp_path / "smoke"
    copy_shared(grid, results)
    shutil.copytree(RunDir.of(grid, "bc", 0).path, RunDir.of(results, "bc", 0).path)
    before = done_mtimes(results, ["bc"])
    done = compare(["bc", "dagger"], 1, SMOKE, results, executor="ray", workers=2,
                   progress=False).summaries
    assert [s["algo"] for s in done] == ["dagger"]
    assert done_mtimes(results, ["bc"]) == before
    reference = summary(RunDir.of(grid, "dagger", 0).path)
    assert summary_metrics(done[0]) == summary_metrics(reference)
    assert summary(RunDir.of(results, "dagger", 0).path) == done[0]
    assert done[0]["queries_total"] == N * T
    assert not ray.is_initialized()  # the instance it started is shut down


def kill_ray_worker_in(run: RunDir, found: list) -> None:
    """SIGKILL the Ray worker of ``run`` (its task is named after the run) once it has written
    its first row, with both aggregation iterations still to go."""
    import psutil

    deadline = time.monotonic() + HANG_GUARD_S
    while time.monotonic() < deadline:
        if run.iterations.exists():
            for process in psutil.process_iter(["cmdline"]):
                if run.name in " ".join(process.info["cmdline"] or []):
                    process.kill()
                    found.append(process.pid)
                    return
        time.sleep(0.01)


@pytest.mark.slow
def test_a_killed_ray_worker_fails_its_job_only_and_the_same_compare_resumes_it(grid, tmp_path):
    """A worker killed mid-job is that job's failure: the other job finishes, compare raises
    naming the killed one, and rerunning it resumes to the uninterrupted run's metrics.
    ``slow`` (25 s, two Ray starts): ``pytest -m slow -k killed_ray``."""
    pytest.importorskip("ray")
    import threading

    from sdagger_cli.runs.jobs import JobsFailed

    results = tmp_path / "smoke"
    copy_shared(grid, results)
    dagger = RunDir.of(results, "dagger", 0)
    killed: list[int] = []
    killer = threading.Thread(target=kill_ray_worker_in, args=(dagger, killed))
    killer.start()
    with pytest.raises(JobsFailed, match=r"1 job\(s\) failed: dagger/seed_0 .*rerun") as caught:
        compare(["bc", "dagger"], 1, SMOKE, results, executor="ray", workers=2, progress=False)
    killer.join()
    assert killed, "the dagger worker was never found to kill"
    outcome = caught.value.outcome
    assert [s["algo"] for s in outcome.summaries] == ["bc"]
    assert not dagger.finished and dagger.iterations.exists()
    done = compare(["bc", "dagger"], 1, SMOKE, results, executor="ray", workers=2,
                   progress=False)
    assert [job.name for job in done.finished] == ["bc/seed_0"]
    reference = RunDir.of(grid, "dagger", 0)
    assert summary_metrics(done.summaries[0]) == summary_metrics(summary(reference.path))
    assert without_wall(read_rows(dagger.iterations)) == without_wall(
        read_rows(reference.iterations))


def full_disk_at(commit: int, real):
    """io.atomic_write, except that the ``commit``-th write of an iterations.csv fails with
    OSError(ENOSPC) after its temporary file is written."""
    import errno

    writes = []

    def full_disk(path, write):
        if Path(path).name == "iterations.csv":
            writes.append(path)
            if len(writes) == commit:
                def fail(tmp):
                    write(tmp)
                    raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
                return real(path, fail)
        return real(path, write)

    return full_disk


def test_a_full_disk_mid_run_keeps_earlier_files_and_resume_continues(grid, tmp_path,
                                                                      monkeypatch):
    """OSError(ENOSPC) on committing iteration 2: rows 0-1 and every file before stay intact,
    no temporary file is left, and --resume ends with the uninterrupted run's metrics."""

    import sdagger_cli.io as io_module

    results = tmp_path / "smoke"
    copy_shared(grid, results)
    run = RunDir.of(results, "dagger", 0)
    real = io_module.atomic_write
    monkeypatch.setattr(io_module, "atomic_write", full_disk_at(3, real))  # row 0, 1, then 2
    with pytest.raises(OSError, match="No space left"):
        Run(config("dagger"), 0, results).execute(progress=False)
    monkeypatch.setattr(io_module, "atomic_write", real)
    rows = read_rows(run.iterations)
    assert [row["iteration"] for row in rows] == ["0", "1"]
    assert not run.finished
    assert not [p for p in run.path.iterdir() if p.name.startswith(".")]
    reference = RunDir.of(grid, "dagger", 0)
    assert without_wall(rows) == without_wall(read_rows(reference.iterations))[:2]
    resumed = Run(config("dagger"), 0, results, resume=True).execute(progress=False)
    assert summary_metrics(resumed) == summary_metrics(summary(reference.path))


def test_a_second_compare_skips_the_jobs_another_holds_and_says_so(grid, tmp_path):
    """Each run directory stays single-writer: a job that another process holds is skipped,
    named, and the rest of the grid runs."""
    results = tmp_path / "smoke"
    copy_shared(grid, results)
    lines = []
    with RunDir.of(results, "dagger", 0).exclusive():
        outcome = compare(["bc", "dagger"], 1, SMOKE, results, workers=1, progress=False,
                          log=lines.append)
    assert [s["algo"] for s in outcome.summaries] == ["bc"]
    assert [job.name for job in outcome.in_use] == ["dagger/seed_0"]
    assert lines == ["skipped 1 job(s) in use by another sdagger process: dagger/seed_0; "
                     "rerun this compare once it ends to check them"]
    assert not RunDir.of(results, "dagger", 0).path.exists()


def test_compare_plan_lists_each_algorithms_seeds_by_state_and_writes_nothing(
        grid, tmp_path, monkeypatch, capsys):
    """`compare --plan`: per algorithm its finished seeds, those another process holds and
    those left to run, as the same compare would find them; nothing is run or written."""
    from conftest import call_main

    base = tmp_path / "results"
    copy_shared(grid, base / "smoke")
    shutil.copytree(RunDir.of(grid, "bc", 0).path, RunDir.of(base / "smoke", "bc", 0).path)
    plan = ["compare", "--plan", "--algos", "bc,dagger", "--seeds", "3", *SMOKE]

    def tree() -> list:
        return sorted((str(p), p.stat().st_mtime_ns) for p in base.rglob("*"))

    with RunDir.of(base / "smoke", "dagger", 1).exclusive():
        before = tree()
        code, out, err = call_main(monkeypatch, capsys, *plan, "--results", str(base))
        assert tree() == before
    assert (code, err) == (0, "")
    header, *per_algo = out.splitlines()
    assert header == f"compare: 6 job(s) in {base / 'smoke'}, 1 finished"
    assert sorted(per_algo) == ["  bc: finished 0; to run 1-2",
                                "  dagger: running 1; to run 0, 2"]
    fresh = tmp_path / "fresh"
    code, out, _ = call_main(monkeypatch, capsys, *plan, "--results", str(fresh))
    assert code == 0 and "6 job(s)" in out and not fresh.exists()


@pytest.mark.parametrize("kwargs, message", [
    ({"algos": ["bc", "nope"]}, "unknown algorithm 'nope'"),
    ({"seeds": 0}, "--seeds"),
    ({"executor": "dask"}, "--executor"),
    ({"overrides": [*SMOKE, "loop.iterations=abc"]}, "loop.iterations"),
    ({"algos": ["bc", "selective"], "overrides": [*SMOKE, "+algo.bogus=1"]}, "bogus"),
    ({"algos": ["safedagger"], "overrides": [*SMOKE, "algo.unsafe_threshold=2"]},
     "unsafe_threshold"),
    ({"algos": ["bc", "selective"], "overrides": [*SMOKE, "+algo.bogus=1"],
      "executor": "ray"}, "bogus"),
])
def test_compare_bad_input_writes_nothing(tmp_path, monkeypatch, kwargs, message):
    """Everything, algorithm parameters included, is checked before any job starts."""
    import sdagger_cli.runs.grid as compare_module

    def no_run(*args, **kwargs):
        raise AssertionError("a job was started despite bad input")

    monkeypatch.setattr(compare_module, "run_local", no_run)
    monkeypatch.setattr(compare_module, "run_ray", no_run)
    arguments = {"algos": ["bc"], "seeds": 1, "overrides": SMOKE, "executor": "local", **kwargs}
    with pytest.raises(UserInputError, match=message):
        compare(arguments["algos"], arguments["seeds"], arguments["overrides"], tmp_path,
                executor=arguments["executor"], workers=2, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_a_run_directory_in_use_is_refused(tmp_path):
    run = RunDir.of(tmp_path, "dagger", 0)
    with run.exclusive():
        with pytest.raises(UserInputError, match="in use by another sdagger process"):
            Run(config("dagger"), 0, tmp_path).execute(progress=False)
    assert not run.path.exists()


def test_resume_with_a_different_config_is_refused(grid, tmp_path):
    results = tmp_path / "smoke"
    copy_runs(grid, results, "dagger")
    with pytest.raises(UserInputError, match="different config.*loop.retrain_epochs"):
        Run(config("dagger", "loop.retrain_epochs=3"), 0, results,
            resume=True).execute(progress=False)


def test_stress_tracks_are_evaluated_at_the_end_with_their_own_stream(grid, tmp_path):
    """loop.stress_tracks: the returned policy drives each stress track at the end; summary.json
    keeps the safety figures; the paper's test tracks and every iteration are unchanged."""
    from sdagger_cli.runs.records import STRESS_KEYS
    from sdagger_cli.sim.track_file import load_track

    results = tmp_path / "smoke"
    copy_shared(grid, results)
    overrides = ("loop.stress_tracks=[stress_tight,stress_narrow]", "loop.stress_samples=400")
    done = Run(config("dagger", *overrides), 0, results).execute(progress=False)
    reference = summary(RunDir.of(grid, "dagger", 0).path)
    assert summary_metrics({k: v for k, v in done.items() if k != "stress"}) == \
        summary_metrics(reference)
    assert without_wall(read_rows(RunDir.of(results, "dagger", 0).iterations)) == \
        without_wall(read_rows(RunDir.of(grid, "dagger", 0).iterations))
    assert list(done["stress"]) == ["stress_tight", "stress_narrow"]
    for track, result in done["stress"].items():
        assert set(result) == set(STRESS_KEYS)
        km = result["distance_m"] / 1000
        assert result["offroad_events"] == pytest.approx(result["offroad_per_km"] * km)
        laps_driven = result["distance_m"] / load_track(track).length
        assert result["clean_laps"] <= laps_driven
        attempts = result["clean_laps"] + result["offroad_events"]
        assert result["full_lap_share"] == (result["clean_laps"] / attempts if attempts else None)
    assert done["stress"]["stress_tight"] != done["stress"]["stress_narrow"]


def test_ensembles_of_one_seed_share_their_initial_members_trained_once(grid):
    """EnsembleDAgger's K - 1 extra initial members live in the shared start: the grid's two
    ensembles of seed 0 (run side by side) trained them once between them and start from the
    same ensemble, member for member."""
    members = sorted((grid / "_shared").rglob("member_*.pt"))
    assert len(members) == config("ensembledagger").algo["members"] - 1
    for k in range(len(members) + 1):
        ours, theirs = (load_checkpoint(RunDir.of(grid, algo, 0).iteration_dir(0)
                                        / f"policy_{k}.pt")
                        for algo in ("ensembledagger", "thriftydagger"))
        for name, tensor in ours.model.state_dict().items():
            assert torch.equal(tensor, theirs.model.state_dict()[name]), (k, name)
    # and a rerun of the initial ensemble loads them: nothing is trained again
    before = {path: path.stat().st_mtime_ns for path in members}
    algorithm = build_algorithm(config("thriftydagger"))
    d0 = Dataset(next((grid / "_shared").rglob("d0"))).samples
    pi0 = load_checkpoint(next((grid / "_shared").rglob("pi0.pt")), "cpu")
    rerun = algorithm.initial_learner(pi0, d0, torch_rng(0, "init"),
                                      partial(shared_members, algorithm.config, 0, grid, d0))
    assert {path: path.stat().st_mtime_ns for path in members} == before
    first = load_checkpoint(RunDir.of(grid, "thriftydagger", 0).iteration_dir(0) / "policy_1.pt")
    assert all(torch.equal(t, first.model.state_dict()[n])
               for n, t in rerun.members[1].model.state_dict().items())


def test_two_processes_split_the_members_instead_of_waiting(grid, tmp_path):
    """While another process holds member A's lock, shared_members trains B first and waits
    for A only when nothing else is left; A's holder giving up without a file (it died), it
    trains A itself."""
    import threading

    results = tmp_path / "smoke"
    copy_shared(grid, results)
    for member in (results / "_shared").rglob("members"):
        shutil.rmtree(member)
    cfg = config("ensembledagger")
    d0 = Dataset(next((results / "_shared").rglob("d0"))).samples
    shared = SharedDir.of(results, shared_key(cfg), 0)
    out = {}
    with shared.member_locked(11):  # "another process" holds member 11
        worker = threading.Thread(target=lambda: out.update(
            policies=shared_members(cfg, 0, results, d0, [11, 22])))
        worker.start()
        deadline = time.monotonic() + HANG_GUARD_S
        while not shared.member(22).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert shared.member(22).exists() and not shared.member(11).exists()
    worker.join(timeout=HANG_GUARD_S)
    assert len(out["policies"]) == 2 and shared.member(11).exists()
    assert shared.member(22).stat().st_mtime_ns < shared.member(11).stat().st_mtime_ns
