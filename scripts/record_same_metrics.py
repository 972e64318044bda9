"""Record the same-metrics fixtures of tests/test_same_metrics.py: the five paper algorithms
of a preset at seed 0, run by compare's local executor (2 workers, 1 torch thread each, the
AVX2 kernel cap that sdagger_cli sets on import), each as ``{"summary": summary.json less
wall_s, "iterations": iterations.csv's rows less wall_s}`` in
``tests/fixtures/metrics/<preset>/<algo>.json``.

    PYTHONPATH=src .venv/bin/python scripts/record_same_metrics.py smoke demo

Run it from the commit whose numbers the fixtures are to hold, and write that commit, the
protocol version and the host line into tests/fixtures/metrics/README.md.
"""

from __future__ import annotations

import csv
import json
import sys
import tempfile
from pathlib import Path

from sdagger_cli.runs.grid import compare
from sdagger_cli.runs.records import summary_metrics
from sdagger_cli.runs.rundir import RunDir, find_runs

ALGOS = ["selective", "safedagger", "ensembledagger", "dagger", "bc"]
FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "metrics"


def metrics(run: RunDir) -> dict:
    """What the fixtures hold of a run: its summary and its rows, without their timings."""
    with open(run.iterations, newline="") as handle:
        rows = [{k: v for k, v in row.items() if k != "wall_s"}
                for row in csv.DictReader(handle)]
    return {"summary": summary_metrics(json.loads(run.summary.read_text())),
            "iterations": rows}


def record(preset: str, results: Path) -> dict[str, dict]:
    """The metrics of :data:`ALGOS` on ``experiment=<preset>``, run into ``results``."""
    compare(ALGOS, 1, [f"experiment={preset}", "train.device=cpu"], results, workers=2,
            progress=False)  # the fixtures are CPU numbers, whatever the host has
    return {run.algo: metrics(run) for run in find_runs(results)}


def main(presets: list[str]) -> None:
    for preset in presets:
        with tempfile.TemporaryDirectory() as work:
            found = record(preset, Path(work))
        folder = FIXTURES / preset
        folder.mkdir(parents=True, exist_ok=True)
        for algo, payload in sorted(found.items()):
            text = json.dumps(payload, indent=1, sort_keys=True)
            (folder / f"{algo}.json").write_text(text + "\n")
        print(f"{folder}: {', '.join(sorted(found))}")


if __name__ == "__main__":
    main(sys.argv[1:] or ["smoke", "demo"])
