"""No refactor moves a number: the five paper algorithms' summary.json and iterations.csv
(less wall_s) of ``experiment=smoke`` and ``experiment=demo`` at seed 0 equal the fixtures of
tests/fixtures/metrics/, which scripts/record_same_metrics.py wrote (its README there names the
commit, the protocol version and the host they come from).

Bit-identical floats need the same torch build and CPU kernels (capped at AVX2 on x86 by
sdagger_cli._cap_cpu_kernels), so this is ``slow``: ``make test-slow``, or
``pytest -m slow tests/test_same_metrics.py``.
"""

from __future__ import annotations

import json

import pytest

from conftest import load_script

record = load_script("record_same_metrics")


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["smoke", "demo"])
def test_metrics_equal_the_recorded_fixtures(tmp_path, preset):
    found = record.record(preset, tmp_path)
    assert sorted(found) == sorted(record.ALGOS)
    for algo, metrics in found.items():
        before = json.loads((record.FIXTURES / preset / f"{algo}.json").read_text())
        assert metrics["summary"] == before["summary"], algo
        assert metrics["iterations"] == before["iterations"], algo
