"""The unsafe detector trained where it is used: ``algo.detector=own_drive`` (algorithms.detector,
a named variant). A smoke run's bookkeeping (each drive charged to
the round it gates, pi_N not driving, front-camera labels, the summary's totals), the class head
learning the learner's own error and nothing else changing, resume after a failed commit,
``holdout`` one override away, Selective SafeDAgger's weakness coefficients on the drives
(``algo.weakness_on=own_drive``), the dedicated safety network
(``algo.detector_network=dedicated``), and bad values refused."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import call_main
from sdagger_cli.algorithms.detector import (
    own_drive_params,
    retrain_class_head,
)
from sdagger_cli.algorithms.selective import choose_classes
from sdagger_cli.data.store import Dataset
from sdagger_cli.labels import SAFE, UNSAFE_CLASS_NAMES
from sdagger_cli.learning.checkpoint import load_checkpoint, load_learner
from sdagger_cli.learning.evaluate import validation_report
from sdagger_cli.learning.policy import GatedPolicy
from sdagger_cli.runs.loop import build_algorithm
from sdagger_cli.runs.records import check_run, read_iterations, run_facts, summary_metrics
from sdagger_cli.runs.rundir import RunDir, SharedDir
from sdagger_cli.runs.shared import shared_key
from test_experiment import (
    N,
    T,
    config,
    copy_shared,
    full_disk_at,
    read_rows,
    summary,
    without_wall,
)

L = 6
OWN_DRIVE = ("algo.detector=own_drive",)  # the smoke preset charges L labels per drive


@pytest.fixture(scope="module")
def own_drive(smoke_grid, tmp_path_factory) -> tuple[Path, RunDir]:
    """SafeDAgger seed 0 on the smoke preset under own_drive, from the grid's shared start."""
    from sdagger_cli.runs.loop import Run

    assert smoke_grid["compare"].returncode == 0, smoke_grid["compare"].stderr
    results = tmp_path_factory.mktemp("own_drive") / "smoke"
    copy_shared(smoke_grid["results"], results)
    Run(config("safedagger", *OWN_DRIVE), 0, results).execute(progress=False)
    return results, RunDir.of(results, "safedagger", 0)


DEDICATED = (*OWN_DRIVE, "algo.detector_network=dedicated")


@pytest.fixture(scope="module")
def dedicated(smoke_grid, tmp_path_factory) -> tuple[Path, RunDir]:
    """SafeDAgger seed 0 on the smoke preset with a dedicated safety network (its own xdist
    group: it needs no other module fixture)."""
    from sdagger_cli.runs.loop import Run

    assert smoke_grid["compare"].returncode == 0, smoke_grid["compare"].stderr
    results = tmp_path_factory.mktemp("dedicated") / "smoke"
    copy_shared(smoke_grid["results"], results)
    Run(config("safedagger", *DEDICATED), 0, results).execute(progress=False)
    return results, RunDir.of(results, "safedagger", 0)


def test_holdout_is_the_default_and_own_drive_one_override_of_the_two_gated_by_the_class_head():
    for algo in ("safedagger", "selective"):
        assert own_drive_params(build_algorithm(config(algo))) is None
        params = own_drive_params(build_algorithm(config(algo, "algo.detector=own_drive")))
        assert params is not None and params.detector_labels == L  # the smoke preset's
    for algo in ("dagger", "bc", "ensembledagger", "lazydagger"):
        assert own_drive_params(build_algorithm(config(algo))) is None
    cases = [("selective", ()), ("safedagger", OWN_DRIVE), ("selective", OWN_DRIVE),
             ("selective", (*OWN_DRIVE, "algo.weakness_on=own_drive"))]
    assert [getattr(build_algorithm(config(algo, *overrides)).params, "weakness_on", "") ==
            "own_drive"
            for algo, overrides in cases] == [False, False, False, True]


def test_holdout_spends_no_label_on_the_detector(smoke_grid, tmp_path):
    from sdagger_cli.runs.loop import Run

    results = tmp_path / "smoke"
    copy_shared(smoke_grid["results"], results)  # no module fixture: any xdist worker
    Run(config("safedagger", "algo.detector=holdout"), 0, results).execute(progress=False)
    run = RunDir.of(results, "safedagger", 0)
    rows = read_iterations(run.iterations)
    assert [row.detector_labels for row in rows] == [0] * (N + 1)
    assert all(row.queries == T or row.capped for row in rows[1:])
    assert not run.algorithm_data.exists()


def shared_pi0(results: Path):
    shared = SharedDir.of(results, shared_key(config("safedagger")), 0)
    return load_checkpoint(shared.pi0, "cpu")


def test_each_drive_is_charged_to_the_round_it_gates(own_drive):
    _, run = own_drive
    rows = read_iterations(run.iterations)
    assert [row.detector_labels for row in rows] == [0] + [L] * N
    for row in rows[1:]:
        assert row.queries + L == T or (row.capped and row.queries + L < T)
    drives = Dataset(run.algorithm_data)
    assert drives.rounds == [f"pi_{i}" for i in range(N)]  # pi_N gates no round: no drive
    assert len(drives) == N * L
    assert set(drives.samples.camera.tolist()) == {0}  # the front camera: what the policy sees
    result = summary(run.path)
    assert result["queries_per_iteration"] == [row.queries + L for row in rows[1:]]
    assert result["queries_total"] == sum(result["queries_per_iteration"])
    check_run(rows, result, run_facts(run_config(run), "config"), "safedagger", 0, "rows",
              "summary")


def run_config(run: RunDir) -> dict:
    import yaml

    return yaml.safe_load(run.config.read_text())


def test_the_drive_retrains_the_class_head_and_nothing_else(own_drive):
    results, run = own_drive
    pi0 = shared_pi0(results)
    learner = load_learner(run.iteration_dir(0), config("safedagger", *OWN_DRIVE))
    before, after = pi0.model.state_dict(), learner.model.state_dict()
    changed = {name for name in before if not torch.equal(before[name], after[name])}
    assert changed and all(name.startswith("class_head") for name in changed)


def test_a_dedicated_network_gates_pi_i_and_learns_its_whole_copy(dedicated):
    """pi_0 drives unchanged; its safety network, saved beside it, is a copy of its whole
    network with the trunk retrained too; the loaded learner drives with pi_0's actions and
    gates with the copy's class probabilities."""
    results, run = dedicated
    pi0 = shared_pi0(results)
    learner = load_learner(run.iteration_dir(0), config("safedagger", *DEDICATED))
    assert isinstance(learner, GatedPolicy)
    driver, detector = learner.driver.model.state_dict(), learner.detector.model.state_dict()
    assert all(torch.equal(pi0.model.state_dict()[name], driver[name]) for name in driver)
    changed = {name.split(".")[0] for name in driver
               if not torch.equal(driver[name], detector[name])}
    assert "class_head" in changed and changed - {"class_head"}, changed
    drives = Dataset(run.algorithm_data).samples
    gated, alone, safety = (n.predict(drives) for n in (learner, pi0, learner.detector))
    assert np.array_equal(gated.actions, alone.actions)
    assert np.array_equal(gated.class_probs, safety.class_probs)
    assert not np.array_equal(gated.class_probs, alone.class_probs)
    assert (run.best / "detector.pt").is_file()
    for i in range(N + 1):
        assert (run.iteration_dir(i) / "detector.pt").is_file()


@pytest.mark.parametrize("network", ["shared_head", "dedicated"])
@pytest.mark.parametrize("error_deg, expect_safe", [(0.0, True), (10.0, False)])
def test_the_detector_learns_the_learners_own_error(own_drive, network, error_deg, expect_safe):
    """Relabelled drives whose expert actions are the learner's own predictions (l2 = 0: safe)
    or 10 degrees of steering away (unsafe): the retrained head, or the dedicated network,
    says so on every state."""
    from sdagger_cli.algorithms.detector import train_dedicated_detector

    results, run = own_drive
    pi0 = shared_pi0(results)
    drives = Dataset(run.algorithm_data).samples
    predicted = pi0.predict(drives).actions.copy()
    predicted[:, 0] += np.radians(error_deg)
    labelled = dataclasses.replace(drives, actions=predicted)
    fit, epochs, lr = ((train_dedicated_detector, 100, 1e-3) if network == "dedicated"
                       else (retrain_class_head, 200, 1e-2))
    detector = fit(pi0, labelled, config("safedagger"), torch.Generator().manual_seed(0),
                   epochs=epochs, lr=lr)
    p_safe = detector.predict(labelled).class_probs[:, SAFE]
    assert (p_safe > 0.5).all() if expect_safe else (p_safe < 0.5).all(), p_safe


def test_a_failed_commit_resumes_to_the_uninterrupted_run(own_drive, tmp_path, monkeypatch):
    """The commit of row 1 fails after pi_1's drive was kept: the resumed run drops that drive,
    draws it again from its seed stream and ends as the uninterrupted run did."""
    resumes_to_the_reference(*own_drive, OWN_DRIVE, tmp_path, monkeypatch)


def test_a_failed_commit_resumes_to_the_uninterrupted_run_with_a_dedicated_network(
        dedicated, tmp_path, monkeypatch):
    """The same with a dedicated safety network: detector.pt is rebuilt as it was."""
    resumes_to_the_reference(*dedicated, DEDICATED, tmp_path, monkeypatch)


def resumes_to_the_reference(reference_results: Path, reference: RunDir, overrides, tmp_path,
                             monkeypatch) -> None:
    import sdagger_cli.io as io_module
    from sdagger_cli.runs.loop import Run

    results = tmp_path / "smoke"
    copy_shared(reference_results, results)
    real = io_module.atomic_write
    monkeypatch.setattr(io_module, "atomic_write", full_disk_at(2, real))  # row 0, then row 1
    with pytest.raises(OSError, match="No space left"):
        Run(config("safedagger", *overrides), 0, results).execute(progress=False)
    monkeypatch.setattr(io_module, "atomic_write", real)
    run = RunDir.of(results, "safedagger", 0)
    assert Dataset(run.algorithm_data).rounds == ["pi_0", "pi_1"]
    resumed = Run(config("safedagger", *overrides), 0, results, resume=True).execute(progress=False)
    assert summary_metrics(resumed) == summary_metrics(summary(reference.path))
    assert without_wall(read_rows(run.iterations)) == without_wall(
        read_rows(reference.iterations))
    ours, theirs = Dataset(run.algorithm_data), Dataset(reference.algorithm_data)
    assert ours.rounds == theirs.rounds
    assert np.array_equal(ours.samples.images, theirs.samples.images)
    assert np.array_equal(ours.samples.actions, theirs.samples.actions)
    for i in range(N + 1):  # a dedicated network's weights, where there is one
        theirs_pt = reference.iteration_dir(i) / "detector.pt"
        ours_pt = run.iteration_dir(i) / "detector.pt"
        assert ours_pt.is_file() == theirs_pt.is_file()
        if theirs_pt.is_file():
            a, b = (load_checkpoint(f, "cpu").model.state_dict() for f in (ours_pt, theirs_pt))
            assert all(torch.equal(a[name], b[name]) for name in a)


def test_weakness_on_own_drive_picks_the_classes_from_the_drives(smoke_grid, tmp_path):
    """Round i's dominant and allowable classes are choose_classes over pi_{i-1}'s report on
    the drives so far (pi_0..pi_{i-1}, i x L states); under the default they come from the
    validation set's weakness columns, and the two differ in some round of this run."""
    from sdagger_cli.runs.loop import Run

    results = tmp_path / "smoke"
    copy_shared(smoke_grid["results"], results)  # no module fixture: any xdist worker
    overrides = (*OWN_DRIVE, "algo.weakness_on=own_drive")
    cfg = config("selective", *overrides)
    Run(cfg, 0, results).execute(progress=False)
    run = RunDir.of(results, "selective", 0)
    rows, drives = read_iterations(run.iterations), Dataset(run.algorithm_data).samples
    params = build_algorithm(cfg).params
    by_validation = []
    for i in range(1, N + 1):
        learner = load_learner(run.iteration_dir(i - 1), cfg)
        report = validation_report(learner, drives.take(np.arange(i * L)), cfg.labels)
        dominant, allowable = choose_classes(report["per_class"], params.dominant_classes,
                                             params.allowable_l2)
        assert rows[i].dominant == ";".join(dominant)
        assert rows[i].allowable == ";".join(allowable)
        weakness = {name: rows[i - 1].weakness[name] for name in UNSAFE_CLASS_NAMES}
        by_validation.append(sorted(UNSAFE_CLASS_NAMES, key=lambda n: (
            -weakness[n], UNSAFE_CLASS_NAMES.index(n)))[:params.dominant_classes])
    assert by_validation != [row.dominant.split(";") for row in rows[1:]]


@pytest.mark.parametrize("overrides, field", [
    (["algo.detector=everywhere"], "algo.detector"),
    (["algo.weakness_on=everywhere"], "algo.weakness_on"),
    (["algo.detector_network=both"], "algo.detector_network"),
    (["algo.weakness_on=own_drive"], "algo.weakness_on"),
    (["algo.detector=own_drive", f"algo.detector_labels={T}"], "algo.detector_labels"),
    (["algo.detector_labels=0"], "algo.detector_labels"),
])
def test_a_bad_detector_setting_is_one_line_before_any_work(monkeypatch, capsys, tmp_path,
                                                            overrides, field):
    code, out, err = call_main(monkeypatch, capsys, "run", "--algo", "selective", "--results",
                               str(tmp_path / "r"), "experiment=smoke", *overrides)
    assert code == 2 and err.startswith("sdagger: error: ") and err.count("\n") == 1, err
    assert field in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


def test_the_report_counts_the_own_drive_labels_among_the_queries(own_drive):
    import csv

    from sdagger_cli.report.build import write_report

    results, run = own_drive
    write_report(results, tables_only=True)
    with open(results / "report" / "summary_table.csv", newline="") as handle:
        row = next(r for r in csv.DictReader(handle) if r["algo"] == "safedagger")
    assert float(row["detector_labels_total"]) == N * L
    assert float(row["queries_total"]) == summary(run.path)["queries_total"]


@pytest.mark.parametrize("cars, stride", [(4, 10), (4, 30), (3, 10), (1, 7), (4, 1)])
def test_an_own_drive_labels_every_car_once_a_stride_of_its_steps(cars, stride):
    """Labels come from every car, each car's a stride of its own steps apart, the cars'
    phases staggered; the old count over all cars in order labelled only cars 0 and 2 of 4
    at an even stride."""
    from sdagger_cli.algorithms.detector import _LabelEveryKth, own_drive_steps
    from sdagger_cli.algorithms.types import Plan, StepView
    from sdagger_cli.config.load import load_config
    from sdagger_cli.learning.policy import PolicyOutput

    rule = _LabelEveryKth(load_config([f"loop.rollout_cars={cars}"]), stride)
    output = PolicyOutput(np.zeros(1), np.zeros(1), np.full((1, 7), 1 / 7))
    fleet = [object() for _ in range(cars)]
    queried: dict[int, list[int]] = {k: [] for k in range(cars)}
    rounds = 5 * stride
    for r in range(rounds):  # the rollout's order: car 0, 1, ... each round
        for k, car in enumerate(fleet):
            step = StepView(output, None, np.random.default_rng(0), car)
            if rule.decide(step, Plan()).query:
                queried[k].append(r)
    assert all(queried.values())
    for steps in queried.values():
        assert np.all(np.diff(steps) == stride) and steps[0] < stride
    assert len({steps[0] for steps in queried.values()}) == min(cars, stride)
    labels = sum(map(len, queried.values()))
    assert labels * stride <= own_drive_steps(labels, stride, cars)
