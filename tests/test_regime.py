"""The protocol-3 regime table (report.regime): DAgger - BC per cell and selection rule, read
from summary.json's ``selections``."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sdagger_cli.report import regime
from sdagger_cli.report.paired import selected_mean
from sdagger_cli.report.read import Run
from sdagger_cli.report.selection import selection_table
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir

TRACKS = ("test1", "test2", "test3")


def _run(tmp_path, algo: str, seed: int, l2: dict[str, list[float]], offroad: float,
         eval_l2: list[float]) -> Run:
    """A run whose every rule tests a pi_i with these per-track l2 (no other key is read)."""
    selections = {}
    for rule, values in l2.items():
        per_track = dict(zip(TRACKS, values, strict=True))
        selections[rule] = {"iteration": 0, "test_mean_l2": per_track,
                            "test": {t: {"mean_l2": v, "offroad_per_km": offroad,
                                         "l2_speed": v / 2} for t, v in per_track.items()}}
    rows = [IterationRow(iteration=i, eval_mean_l2=v) for i, v in enumerate(eval_l2)]
    return Run(RunDir(tmp_path / algo / f"seed_{seed}"), rows,
               {"seed": seed, "selections": selections})


def test_the_table_pairs_by_seed_under_each_rule_and_a_cell_borrows_bc(tmp_path):
    rng = np.random.default_rng(3)
    bc, lower, higher = [], [], []
    for seed in range(5):
        base = rng.uniform(1.0, 3.0, 3)
        delta = rng.uniform(0.4, 0.6)
        bc.append(_run(tmp_path, "bc", seed, {r: list(base) for r in regime.RULES}, 1.0,
                       [2.0, 2.0, 2.0]))
        values = {"validation": list(base + 0.1), "closed_loop": list(base),
                  "last": list(base - delta)}
        lower.append((delta, _run(tmp_path, "dagger", seed, values, 1.0, [2.0, 2.5, 2.0 - delta])))
        higher.append(_run(tmp_path, "dagger", seed, {r: list(base + 0.3) for r in regime.RULES},
                           1.0, [2.0, 2.0, 2.0]))
    cells = {"indicator": {"bc": bc, "dagger": [run for _, run in lower]},
             "linear": {"dagger": higher}}
    rows = {(row["cell"], row["rule"]): row for row in regime.cell_rows(cells, "indicator")}
    assert len(rows) == 2 * len(regime.RULES)
    deltas = [d for d, _ in lower]
    last = rows["indicator", "last"]
    assert last["seeds"] == 5 and last["dagger_lower"] == 5
    assert last["difference_l2"][0] == pytest.approx(-np.mean(deltas))
    assert last["verdict"] == "supported"
    assert rows["indicator", "validation"]["difference_l2"][0] == pytest.approx(0.1)
    assert rows["indicator", "validation"]["verdict"] == "not supported"
    assert rows["indicator", "closed_loop"]["dagger_lower"] == 0
    borrowed = rows["linear", "last"]  # linear has no BC of its own: indicator's
    assert borrowed["seeds"] == 5 and borrowed["difference_l2"][0] == pytest.approx(0.3)
    assert borrowed["bc_speed_part"][0] == pytest.approx(last["bc_speed_part"][0])
    text = regime.regime_markdown(list(rows.values()))
    assert text.count("\n") == 2 + len(rows) and "| indicator | last | 5 |" in text
    per_iteration = regime.iteration_differences(cells["indicator"]["dagger"], bc)
    assert per_iteration[1] == pytest.approx([0.5] * 5)
    assert per_iteration[2] == pytest.approx([-d for d in deltas])


def test_a_record_without_selections_has_no_value(tmp_path):
    """A protocol-2 record tested one pi_i: it gives no number under any rule."""
    run = Run(RunDir(tmp_path / "bc" / "seed_0"), [IterationRow(iteration=0)],
              {"seed": 0, "test_mean_l2": {"test1": 1.0}})
    assert all(math.isnan(selected_mean(rule, "mean_l2")(run)) for rule in regime.RULES)
    assert isinstance(run.frame, pd.DataFrame)


def test_the_selection_table_leaves_out_and_names_the_runs_without_selections(tmp_path):
    """A run made before protocol 3 (no ``selections``) has no row and no CSV row, and the
    note names it; the runs with selections keep theirs, their mean over only themselves."""
    with_rules = [_run(tmp_path, "bc", seed, {r: [1.0 + seed, 2.0, 3.0] for r in regime.RULES},
                       0.5, [1.0]) for seed in (0, 2)]
    old = Run(RunDir(tmp_path / "bc" / "seed_1"), [], {"seed": 1})
    older = Run(RunDir(tmp_path / "dagger" / "seed_0"), [], {"seed": 0})
    table = selection_table({"bc": [with_rules[0], old, with_rules[1]], "dagger": [older]})
    assert list(table.shown["seed"]) == ["0", "2", "mean (n=2)"]
    assert list(table.shown["last"]) == ["2.000 (π0)", "2.667 (π0)", "2.333 ± 4.235"]
    assert sorted(set(zip(table.data["algo"], table.data["seed"], strict=True))) == [
        ("bc", 0), ("bc", 2)]
    assert table.notes[-1] == ("Left out, made before protocol 3 and so without selections: "
                               "BC seeds 1; DAgger seeds 0.")
