"""Which pi_i a run returns (runs.select, ``loop.select``), and reselecting a finished run."""

from __future__ import annotations

import json

import pytest

from sdagger_cli.config.load import load_config
from sdagger_cli.errors import UserInputError
from sdagger_cli.runs.loop import Run
from sdagger_cli.runs.records import IterationRow, read_iterations
from sdagger_cli.runs.rundir import RunDir
from sdagger_cli.runs.select import choices, chosen

SMOKE = ["experiment=smoke", "loop.iterations=3"]


def _rows(val: list[float], evaluation: list[float]) -> list[IterationRow]:
    return [IterationRow(iteration=i, val_mean_l2=v, eval_mean_l2=e)
            for i, (v, e) in enumerate(zip(val, evaluation, strict=True))]


def test_each_rule_picks_its_iterate_and_ties_go_to_the_earliest():
    rows = _rows([0.3, 0.1, 0.2, 0.1], [2.0, 3.0, 1.5, 1.5])
    assert choices(rows) == {"validation": 1, "closed_loop": 2, "last": 3}
    older = _rows([0.3, 0.2], [2.0, 1.0])
    older[1].eval_mean_l2 = None  # a record without the column cannot say
    assert chosen(older, "closed_loop") is None and chosen(older, "validation") == 1


def test_loop_select_is_checked_up_front():
    with pytest.raises(UserInputError, match="loop.select must be one of"):
        load_config(["loop.select=best"])


def _summary(run: RunDir) -> dict:
    summary = json.loads(run.summary.read_text())
    summary.pop("wall_s")
    return summary


def test_a_finished_run_reselected_equals_one_made_with_the_rule(tmp_path):
    """Every rule's pi_i is tested in every run, and ``--resume`` with another loop.select
    only re-finishes the run: its records equal a run made with that rule (wall_s aside)."""
    made = Run(load_config(SMOKE, "dagger"), 0, tmp_path / "a").execute(progress=False)
    run = RunDir.of(tmp_path / "a", "dagger", 0)
    rows = run.iterations.read_text()
    picks = choices(read_iterations(run.iterations))
    assert made["best_iteration"] == picks["validation"] != picks["last"]  # a real change
    assert {rule: entry["iteration"] for rule, entry in made["selections"].items()} == picks
    assert made["selections"]["validation"]["test"] == made["test"]
    Run(load_config([*SMOKE, "loop.select=last"], "dagger"), 0, tmp_path / "a",
        resume=True).execute(progress=False)
    fresh = RunDir.of(tmp_path / "b", "dagger", 0)
    Run(load_config([*SMOKE, "loop.select=last"], "dagger"), 0,
        tmp_path / "b").execute(progress=False)
    assert run.finished and run.iterations.read_text() == rows
    assert _summary(run) == _summary(fresh)
    assert _summary(run)["best_iteration"] == 3 == picks["last"]
    assert run.config.read_text() == fresh.config.read_text()
    assert "reselecting with loop.select=last" in run.log.read_text()
    with pytest.raises(UserInputError, match="made with a different config"):
        Run(load_config([*SMOKE, "loop.select=closed_loop", "train.lr=0.01"], "dagger"), 0,
            tmp_path / "a", resume=True).execute(progress=False)


@pytest.mark.parametrize("preset, select, beta, noise, cars, last_batch, warm", [
    ("paper", "validation", "indicator", 0.0, 16, "merge", False),  # protocol 4: from scratch
    ("paper_v2", "validation", "linear", 3.0, 4, "keep", True),  # protocol 2's settings, named
])
def test_the_paper_presets_are_the_protocols_they_name(preset, select, beta, noise, cars,
                                                       last_batch, warm):
    config = load_config([f"experiment={preset}"], algo="dagger")
    assert (config.loop.select, config.algo["beta_schedule"], config.data.speed_noise,
            config.eval.cars, config.train.last_batch, config.loop.warm_start) == (
        select, beta, noise, cars, last_batch, warm)
    assert load_config([f"experiment={preset}"], algo="bc").algo == {  # DAgger's alone
        "members": 1, "bootstrap": False}
