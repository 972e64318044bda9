"""The restructuring into subpackages changed no number: every algorithm's summary.json and
iterations.csv (less wall_s) of ``experiment=smoke`` and ``experiment=demo`` at seed 0 equal the
records the flat layout wrote (commit 39e5e83, 2 workers of 1 torch thread each, this repo's
pinned torch; tests/fixtures/metrics/).

Bit-identical floats need the same torch build and CPU kernels, so this is ``slow`` (CI's
machine may differ): run it with ``pytest -m slow tests/test_same_metrics.py`` (demo: ~5 min).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdagger_cli.runs.grid import compare
from sdagger_cli.runs.records import read_summary, summary_metrics
from sdagger_cli.runs.rundir import find_runs

FIXTURES = Path(__file__).parent / "fixtures" / "metrics"
ALGOS = ["selective", "safedagger", "ensembledagger", "dagger", "bc"]


def recorded(preset: str, algo: str) -> dict:
    return json.loads((FIXTURES / preset / f"{algo}.json").read_text())


NEW_COLUMNS = {"handback_threshold", "risk_threshold", "risk_failures", "takeovers_novelty",
               "takeovers_risk", "takeovers_margin", "takeovers_heading", "takeovers_classifier",
               "handbacks"}
"""Columns added after the fixtures were recorded, for algorithms these five do not hold:
empty in every row of theirs."""


def csv_rows(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        row.pop("wall_s")
        assert {row.pop(column) for column in NEW_COLUMNS} == {""}, path
        assert row.pop("detector_labels") == "0", path  # added with algo.detector=own_drive
    return rows


AS_RECORDED = {"smoke": ["algo_presets.ensembledagger.members=5"], "demo": []}
"""What a preset has changed since the fixtures were recorded, set back: smoke's ensembles
have held 3 members since session 28 (conf/experiment/smoke.yaml), the fixtures 5."""


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["smoke", "demo"])
def test_metrics_equal_the_flat_layouts_records(tmp_path, preset):
    compare(ALGOS, 1, [f"experiment={preset}", "train.device=cpu", *AS_RECORDED[preset]],
            tmp_path, workers=2, progress=False)  # the fixtures are CPU numbers
    runs = {run.algo: run for run in find_runs(tmp_path)}
    assert sorted(runs) == sorted(ALGOS)
    for algo, run in runs.items():
        before = recorded(preset, algo)
        summary = summary_metrics(json.loads(run.summary.read_text()))
        assert summary == before["summary"], algo
        assert csv_rows(run.iterations) == before["iterations"], algo
        assert read_summary(run.summary)["algo"] == algo
