"""The experiment commands through the real CLI (``python -m sdagger_cli``): the whole smoke
compare plus report, eval and drive of a run's checkpoints, and bad input
(one line on stderr, exit code 2, nothing written)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import HANG_GUARD_S, call_main
from sdagger_cli.algorithms import available
from sdagger_cli.runs.rundir import RunDir

ALGOS = available()
"""compare's default grid: every registered algorithm."""
TABLES = ("query_table", "weakness_table", "test_tracks_table")
FIGURES = ("per_class_l2", "convergence", "queries_per_class")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "sdagger_cli", *args]


def run_cli(*args: str, timeout: float = HANG_GUARD_S) -> subprocess.CompletedProcess:
    return subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout)


def run_many(commands: dict[str, list[str]], timeout: float = HANG_GUARD_S) -> dict:
    """Run several CLI commands side by side; name -> CompletedProcess."""
    started = {name: subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
               for name, args in commands.items()}
    done = {}
    for name, process in started.items():
        out, err = process.communicate(timeout=timeout)
        done[name] = subprocess.CompletedProcess(process.args, process.returncode, out, err)
    return done


def assert_one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, (result.stdout, result.stderr)
    line = result.stderr.strip()
    assert line.startswith("sdagger: error: ") and "\n" not in line, result.stderr
    assert "Traceback" not in result.stderr
    return line


# ------------------------------------------------------------------------ the whole grid


@pytest.fixture
def smoke(smoke_grid):
    """`sdagger compare` of every algorithm, then `sdagger report` (conftest)."""
    return smoke_grid


def test_off_a_terminal_progress_is_plain_lines(smoke):
    """Captured output is not a terminal: no carriage-return bar frames, one plain line per
    finished job (compare) and per artifact (report)."""
    for step in ("compare", "report"):
        assert "\r" not in smoke[step].stderr, step
    lines = smoke["compare"].stderr.splitlines()
    n = len(ALGOS)
    assert [line for line in lines if line.startswith("compare: ") and f"/{n} jobs" in line][-1] \
        .startswith(f"compare: {n}/{n} jobs")


def test_compare_and_report_all_algorithms(smoke):
    assert smoke["compare"].returncode == 0, smoke["compare"].stderr
    assert smoke["report"].returncode == 0, smoke["report"].stderr
    assert f"sdagger report {smoke['results']}" in smoke["compare"].stdout
    for algo in ALGOS:
        run = RunDir.of(smoke["results"], algo, 0).path
        assert (run / "DONE").is_file() and (run / "summary.json").is_file()
    report = smoke["results"] / "report"
    assert f"report: {report}" in smoke["report"].stdout
    for name in TABLES:
        for suffix in (".md", ".csv", ".tex"):
            assert (report / f"{name}{suffix}").stat().st_size > 0, name + suffix
    for name in FIGURES:
        for suffix in (".png", ".pdf"):
            assert (report / f"{name}{suffix}").stat().st_size > 0, name + suffix
    index = (report / "index.md").read_text()
    assert "Missing" not in index
    skipped = index.split("## Skipped", 1)[1].strip().splitlines() if "## Skipped" in index else []
    # the smoke preset has no stress suite (loop.stress_tracks=[]): only its table and figure
    assert skipped == ["- stress_table (no stress tracks in any run's summary)",
                       "- stress (no stress tracks in any run's summary)"]
    query_table = (report / "query_table.md").read_text()
    assert "Selective" in query_table


def test_partial_results_report_what_exists_and_name_what_is_missing(smoke, tmp_path):
    partial = tmp_path / "smoke"
    kept = ("selective", "dagger", "bc")
    shutil.copytree(smoke["results"], partial, ignore=lambda folder, names: [
        n for n in names if n == "report" or (Path(folder) == smoke["results"]
                                              and n in ALGOS and n not in kept)])
    (RunDir.of(partial, "dagger", 0).path / "DONE").unlink()
    result = run_cli("report", str(partial), "--tables-only")  # what it checks: no figure
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0] == result.stderr.strip().splitlines()[-1]
    line = errors[0]
    assert line.startswith("sdagger: error: ") and "Traceback" not in result.stderr
    assert "missing" in line and "dagger/seed_0" in line
    assert "selective" not in line.split("missing", 1)[1]
    report = partial / "report"
    assert f"report: {report}" in result.stdout
    for name in TABLES:
        for suffix in (".md", ".csv", ".tex"):
            assert (report / f"{name}{suffix}").is_file(), name + suffix
    index = (report / "index.md").read_text()
    assert "## Missing" in index and "dagger/seed_0" in index
    runs = index.split("## Runs", 1)[1].split("##", 1)[0]
    assert "(dagger)" not in runs  # the unfinished run is not read
    assert all(f"({algo})" in runs for algo in kept if algo != "dagger")


def test_eval_and_drive_a_runs_checkpoint(smoke):
    run = RunDir.of(smoke["results"], "selective", 0).path
    results = run_many({
        "eval": ["eval", "--checkpoint", str(run / "iter_001"), "--json", "--samples", "60",
                 "experiment=smoke"],
        "drive": ["drive", "--policy", str(run / "iter_001"), "--seconds", "5", "--json"],
    })
    evaluated = results["eval"]
    assert evaluated.returncode == 0, evaluated.stderr
    payload = json.loads(evaluated.stdout)
    assert set(payload) == {"mean_l2", "unsafe_share", "detector", "per_class",
                            "offroad_per_km", "mean_abs_lateral_m", "distance_m"}
    assert set(payload["detector"]) == {"precision", "recall", "auroc", "flagged_share"}
    assert payload["mean_l2"] >= 0 and payload["distance_m"] > 0
    per_class = payload["per_class"]  # every sample is in its maneuver class; safe apart
    assert sum(row["count"] for name, row in per_class.items() if name != "safe") == 60
    assert 0 <= per_class["safe"]["count"] <= 60
    driven = results["drive"]
    assert driven.returncode == 0, driven.stderr
    drive = json.loads(driven.stdout)
    assert set(drive) == {"distance_m", "laps", "offroad_events", "mean_abs_lateral_m"}
    assert drive["distance_m"] > 0


def test_eval_text_output_of_the_best_checkpoint(smoke, monkeypatch, capsys):
    best = RunDir.of(smoke["results"], "selective", 0).path / "best" / "policy_0.pt"
    code, out, _ = call_main(monkeypatch, capsys, "eval", "--checkpoint", str(best), "--track",
                             "test1", "--samples", "20", "experiment=smoke")
    assert code == 0
    assert out.startswith("test1: mean l2") and "n=" in out
    assert "unsafe detector AUROC" in out and "at P(unsafe) > 0.5" in out


# ------------------------------------------------------------------------ bad input


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    """Two bad-input commands as real subprocesses, side by side (exit code, stderr, no
    traceback from a fresh interpreter); the other cases run in this process below."""
    root = tmp_path_factory.mktemp("bad")
    directory = root / "unknown_algo"
    directory.mkdir()
    commands = {"unknown_algo": ["run", "--results", str(directory), "--algo", "nope"],
                "report_missing": ["report", "/does/not/exist"]}
    return {"results": run_many(commands), "dirs": {"unknown_algo": directory}}


def test_an_unknown_algorithm_is_one_line_exit_2_nothing_written(bad):
    line = assert_one_line_error(bad["results"]["unknown_algo"])
    for word in ["unknown algorithm 'nope'", *ALGOS]:
        assert word in line
    assert bad["results"]["unknown_algo"].stdout == ""
    assert list(bad["dirs"]["unknown_algo"].iterdir()) == []  # nothing half-written


def test_a_missing_report_folder_is_one_line_exit_2(bad):
    line = assert_one_line_error(bad["results"]["report_missing"])
    assert "/does/not/exist" in line and not Path("/does/not/exist").exists()


@pytest.mark.parametrize("args, words", [
    (["run", "--algo", "selective", "expert.bogus=1"], ["expert.bogus"]),
    (["run", "--algo", "selective", "loop.iterations=abc"], ["loop.iterations", "abc"]),
])
def test_bad_overrides_one_line_exit_2_nothing_written(monkeypatch, capsys, tmp_path, args,
                                                       words):
    code, out, err = call_main(monkeypatch, capsys, args[0], "--results", str(tmp_path),
                               *args[1:])
    assert code == 2 and out == ""
    line = err.strip()
    assert line.startswith("sdagger: error: ") and "\n" not in line, err
    assert all(word in line for word in words)
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_unusable_results_folder_one_line_exit_2(monkeypatch, capsys, tmp_path):
    blocker = tmp_path / "a_file"  # --results through a file: cannot be created
    blocker.write_text("")
    code, out, err = call_main(monkeypatch, capsys, "run", "--algo", "selective",
                               "--results", str(blocker / "sub"))
    line = err.strip()
    assert code == 2 and line.startswith("sdagger: error: ") and "\n" not in line, err
    assert "--results" in line and "a_file" in line
    assert blocker.is_file() and blocker.read_text() == ""


@pytest.mark.parametrize("args, words", [
    (["run", "--algo", "selective", "+algo.bogus=1"], ["bogus", "selective"]),
    (["run", "--algo", "safedagger", "algo.unsafe_threshold=2"], ["unsafe_threshold"]),
    (["run", "--algo", "selective", "loop.queries_per_iteration=0"], ["queries_per_iteration"]),
    (["run", "--algo", "selective", "experiment=nope"], ["experiment"]),
    (["run", "--algo", "selective", "notakeyvalue"], ["notakeyvalue"]),
    (["run", "--algo", "bc", "--resume", "--force", "experiment=smoke"],
     ["--resume", "--force"]),
    (["compare", "--algos", "bc,nope", "experiment=smoke"], ["unknown algorithm 'nope'"]),
    (["compare", "--algos", " , ", "experiment=smoke"], ["--algos"]),
    (["compare", "experiment=smoke", "loop.iterations=abc"], ["loop.iterations"]),
    (["compare", "--executor", "dask", "experiment=smoke"], ["--executor", "dask"]),
    (["compare", "--algos", "bc,selective", "--executor", "ray", "experiment=smoke",
      "+algo.bogus=1"], ["bogus"]),
])
def test_more_bad_input_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys, args,
                                                        words):
    code, out, err = call_main(monkeypatch, capsys, args[0], "--results", str(tmp_path),
                               *args[1:])
    assert code == 2 and out == ""
    line = err.strip()
    assert line.startswith("sdagger: error: ") and "\n" not in line, err
    for word in words:
        assert word in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, words", [
    (["compare", "--results", "{file}/sub"], ["--results", "a_file"]),
    (["eval", "--checkpoint", "/does/not/exist.pt"], ["/does/not/exist.pt"]),
    (["drive", "--policy", "/does/not/exist.pt", "--seconds", "1"], ["/does/not/exist.pt"]),
])
def test_more_missing_paths_one_line_exit_2(monkeypatch, capsys, tmp_path, args, words):
    (tmp_path / "a_file").write_text("")
    args = [arg.format(file=tmp_path / "a_file") for arg in args]
    code, out, err = call_main(monkeypatch, capsys, *args)
    assert code == 2
    line = err.strip()
    assert line.startswith("sdagger: error: ") and "\n" not in line, err
    for word in words:
        assert word in line


def test_algos_lists_every_algorithm(monkeypatch, capsys):
    code, out, _ = call_main(monkeypatch, capsys, "algos")
    assert code == 0
    lines = out.strip().splitlines()
    assert [line.split()[0] for line in lines] == ALGOS == [
        "selective", "safedagger", "random", "oracle", "ensembledagger", "dagger", "bc",
        "hgdagger", "lazydagger", "thriftydagger", "bc_x5", "dagger_x5"]
    assert lines[7].split(maxsplit=1)[1] == "HG-DAgger             Kelly et al. 2019"
