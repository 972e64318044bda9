"""The TensorBoard tracker (``logger=tensorboard``): every run of a compare gets its own event
file under ``<run>/tb/``, holding every numeric iterations.csv column per iteration and the
final test and stress figures; the records are the same to the bit as without it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdagger_cli.config.load import check_same_config, load_config, save_config
from sdagger_cli.errors import UserInputError
from sdagger_cli.runs.grid import compare
from sdagger_cli.runs.records import read_iterations, summary_metrics
from test_experiment import copy_shared

SMOKE = ["experiment=smoke", "loop.stress_tracks=[stress_tight]", "loop.stress_samples=100"]
ALGOS = ["dagger"]  # the tracker reads the loop's rows; every algorithm writes the same


def test_logger_is_validated_and_changes_no_run_identity(tmp_path):
    with pytest.raises(UserInputError, match="logger must be one of none, tensorboard"):
        load_config(["logger=wandb"])
    saved = tmp_path / "config.yaml"
    save_config(load_config(SMOKE), saved)
    check_same_config(load_config([*SMOKE, "logger=tensorboard"]), saved)  # may resume
    with pytest.raises(UserInputError, match="made with a different config"):
        check_same_config(load_config([*SMOKE, "train.epochs=7"]), saved)


@pytest.fixture(scope="module")
def grids(tmp_path_factory) -> dict[str, Path]:
    pytest.importorskip("tensorboard")
    out = {}
    for logger in ("none", "tensorboard"):
        out[logger] = tmp_path_factory.mktemp(logger) / "smoke"
        if logger == "tensorboard":  # the logger is not in the shared start's key: reuse it
            copy_shared(out["none"], out[logger])
        compare(ALGOS, 1, [*SMOKE, f"logger={logger}"], out[logger], workers=1,
                progress=False, log=lambda *_: None)
    return out


def scalars(folder: Path) -> dict[str, dict[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: {e.step: e.value for e in events.Scalars(tag)}
            for tag in events.Tags()["scalars"]}


def test_tensorboard_logs_every_run_and_changes_no_metric(grids):
    for algo in ALGOS:
        plain, tracked = (grids[k] / algo / "seed_0" for k in ("none", "tensorboard"))
        assert not (plain / "tb").exists()
        assert len(list((tracked / "tb").glob("events.out.tfevents.*"))) == 1  # one per run
        # The tracker reads, never computes: the records are identical to the bit.
        assert ((plain / "iterations.csv").read_text().splitlines()[0]
                == (tracked / "iterations.csv").read_text().splitlines()[0])
        rows = read_iterations(tracked / "iterations.csv")
        for a, b in zip(read_iterations(plain / "iterations.csv"), rows, strict=True):
            assert {**a.flat(), "wall_s": None} == {**b.flat(), "wall_s": None}
        summary = json.loads((tracked / "summary.json").read_text())
        assert summary_metrics(json.loads((plain / "summary.json").read_text())) == (
            summary_metrics(summary))
        # Every numeric column of every row, at step = the iteration (float32 in the file).
        logged = scalars(tracked / "tb")
        for row in rows:
            for column, value in row.flat().items():
                if column == "iteration" or not isinstance(value, bool | int | float):
                    continue
                assert logged[f"iterations/{column}"][row.iteration] == pytest.approx(
                    float(value), rel=1e-6, abs=1e-6), (algo, column, row.iteration)
        last = rows[-1].iteration
        for track, result in summary["test"].items():
            assert logged[f"test/{track}/mean_l2"] == {last: pytest.approx(result["mean_l2"])}
        for track, result in summary["stress"].items():
            assert logged[f"stress/{track}/offroad_per_km"] == {
                last: pytest.approx(result["offroad_per_km"])}
        assert logged["summary/queries_total"] == {last: summary["queries_total"]}
