"""`sdagger report FOLDER --cost` (report.cost): each run's minutes from its summary.json, each
seed's span from its runs' logs, the host each log names; a log it cannot read is one line,
exit 2, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import call_main
from sdagger_cli.report.cost import job_costs, seed_costs
from sdagger_cli.report.read import discover_runs
from sdagger_cli.runs.rundir import RunDir
from test_report import write_run

HOST = "host: Test CPU; torch 2.13.0+cpu, CPU capability AVX2, 1 thread(s)"
STARTS = {("bc", 0): "10:00:00", ("selective", 0): "10:05:00", ("bc", 1): "11:00:00",
          ("selective", 1): "11:00:30"}
"""Each run's first log line's time; each log then runs for (seed + 1) x 10 minutes."""


def write_log(run: RunDir, start: str, minutes: int, resumed: bool = False) -> None:
    hour, minute, second = (int(part) for part in start.split(":"))
    end = f"{hour + (minute + minutes) // 60:02d}:{(minute + minutes) % 60:02d}:{second:02d}"
    lines = [f"2026-12-24 {start} {HOST}", "  a continuation line without a stamp",
             f"2026-12-24 {start} iteration 1: 8 queries"]
    if resumed:
        lines.append(f"2026-12-24 {start} resuming after iteration 1")
    lines.append(f"2026-12-24 {end} done")
    run.log.write_text("\n".join(lines) + "\n")


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "study"
    rng = np.random.default_rng(5)
    for (algo, seed), start in STARTS.items():
        write_run(root, algo, seed, rng)
        write_log(RunDir.of(root, algo, seed), start, (seed + 1) * 10,
                  resumed=(algo, seed) == ("selective", 1))
    write_run(root, "bc", 2, rng)  # a seed only BC finished: in the algorithm table only
    write_log(RunDir.of(root, "bc", 2), "12:00:00", 5)
    return root


def wall_minutes(root, algo, seed) -> float:
    return json.loads(RunDir.of(root, algo, seed).summary.read_text())["wall_s"] / 60


def test_each_seed_spans_its_runs_logs_and_sums_their_summaries_minutes(tree):
    jobs = job_costs(discover_runs(tree)[0])
    assert len(jobs) == 5 and set(jobs["host"]) == {HOST.removeprefix("host: ")}
    seeds = seed_costs(jobs)
    assert list(seeds.index) == [0, 1]  # seed 2 has no Selective run
    assert seeds.loc[0, "span min"] == pytest.approx(15.0)  # 10:00 to selective's 10:15
    assert seeds.loc[1, "span min"] == pytest.approx(20.0 + 0.5)  # 11:00 to 11:20:30
    for seed in (0, 1):
        minutes = [wall_minutes(tree, algo, seed) for algo in ("bc", "selective")]
        assert seeds.loc[seed, "job min, sum"] == pytest.approx(sum(minutes))
        longest = ("bc", "selective")[int(np.argmax(minutes))]
        assert seeds.loc[seed, "longest job"] == f"{longest} {max(minutes):.1f}"
    assert list(seeds["resumed"]) == [False, True]


def test_report_cost_writes_cost_md_naming_the_host(tree, monkeypatch, capsys):
    code, out, err = call_main(monkeypatch, capsys, "report", str(tree), "--tables-only",
                               "--cost")
    assert code == 0, err
    text = (tree / "report" / "cost.md").read_text()
    assert HOST.removeprefix("host: ") in text
    assert "(1 of 2 seeds)" in text  # seed 1 was resumed: its span is left out of the median
    assert "Median span of an uninterrupted seed: 15.0 min" in text
    assert "cost.md" in (tree / "report" / "index.md").read_text()


def test_a_log_without_stamps_is_one_line_and_nothing_is_written(tree, monkeypatch, capsys):
    bad = RunDir.of(tree, "bc", 1).log
    bad.write_text("not a log\n")
    code, out, err = call_main(monkeypatch, capsys, "report", str(tree), "--cost")
    assert code == 2 and err.startswith("sdagger: error: ") and err.count("\n") == 1, err
    assert str(bad) in err and "time stamp" in err and "Traceback" not in err
    assert not (tree / "report").exists()


def test_a_log_before_the_amx_note_is_the_same_host():
    from sdagger_cli.report.cost import same_hosts

    old = "AMD EPYC; torch 2.13.0+cpu, CPU capability AVX2, 1 thread(s)"
    new = "AMD EPYC (no AMX); torch 2.13.0+cpu, CPU capability AVX2, 1 thread(s)"
    other = "Intel Xeon (AMX); torch 2.13.0+cpu, CPU capability AVX512, 1 thread(s)"
    assert same_hosts([old, new, old]) == [new]
    assert same_hosts([old]) == [old]
    assert same_hosts([new, other, old]) == [new, other]
