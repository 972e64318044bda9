"""A resume trusts only what it can verify (runs.manifest): each committed iteration's shards
and checkpoints are recorded by digest before its row, and --resume checks every one of them
before it writes anything. A truncated shard, a checkpoint of another run, an edited manifest
or a file the run never wrote is one line naming the file and what differs, exit 2, with the
run folder untouched; records made before manifests resume, their files said unverified.

The runs are copies of the smoke grid's (conftest.smoke_grid), cut back to an earlier
iteration as a kill would leave them.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from conftest import call_main
from sdagger_cli.config.load import load_config
from sdagger_cli.errors import UserInputError
from sdagger_cli.runs import manifest
from sdagger_cli.runs.loop import Run
from sdagger_cli.runs.records import summary_metrics
from sdagger_cli.runs.rundir import RunDir

SMOKE = ["experiment=smoke"]


@pytest.fixture
def grid(smoke_grid) -> Path:
    assert smoke_grid["compare"].returncode == 0, smoke_grid["compare"].stderr
    return smoke_grid["results"]


def copy_run(grid: Path, results: Path, algo: str = "selective") -> RunDir:
    """The shared start and the seed-0 run of ``algo``, copied from the smoke grid."""
    if not (results / "_shared").exists():
        shutil.copytree(grid / "_shared", results / "_shared")
    shutil.copytree(RunDir.of(grid, algo, 0).path, RunDir.of(results, algo, 0).path)
    return RunDir.of(results, algo, 0)


def cut_back(run: RunDir, iteration: int) -> None:
    """``run`` as a kill after committing ``iteration`` leaves it: the later rows, the summary,
    best/ and DONE gone; the later iterations' files stay, as a kill leaves them."""
    lines = run.iterations.read_text().splitlines(keepends=True)
    run.iterations.write_text("".join(lines[:iteration + 2]))  # the header, rows 0..iteration
    for path in (run.done, run.summary):
        path.unlink()
    shutil.rmtree(run.best)


def snapshot(folder: Path) -> dict:
    """Every path under ``folder``, each file with its size and mtime (a folder's own mtime
    moves with the run's lock file, which the run removes again)."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            if p.is_file() else "folder" for p in sorted(folder.rglob("*"))}


def refused(run: RunDir, results: Path, *fragments: str) -> str:
    """Resume ``run``: one UserInputError line holding ``fragments``; nothing written."""
    before = snapshot(results)
    with pytest.raises(UserInputError) as error:
        Run(load_config(SMOKE, run.algo), 0, results, resume=True).execute(progress=False)
    line = str(error.value)
    assert "\n" not in line and "--force" in line, line
    for fragment in fragments:
        assert fragment in line, line
    assert snapshot(results) == before
    return line


def test_every_committed_iteration_records_the_digest_of_each_file_it_wrote(grid):
    for algo in ("selective", "thriftydagger", "ensembledagger"):
        run = RunDir.of(grid, algo, 0)
        recorded = manifest.read_manifest(run.manifest)
        rows = list(csv.DictReader(run.iterations.read_text().splitlines()))
        assert recorded["since"] == 0
        assert sorted(recorded["iterations"], key=int) == [r["iteration"] for r in rows]
        for key, files in recorded["iterations"].items():
            written = manifest.iteration_files(run, int(key))
            assert sorted(files) == sorted(p.relative_to(run.path).as_posix() for p in written)
            assert all(files[name] == manifest.digest(run.path / name) for name in files)
        last = recorded["iterations"][rows[-1]["iteration"]]
        assert f"data/shard_{len(rows) - 2:05d}.npz" in last  # round N's D'
        assert any(name.startswith(f"iter_{len(rows) - 1:03d}/policy_") for name in last)
    kept = manifest.read_manifest(RunDir.of(grid, "thriftydagger", 0).manifest)["iterations"]
    assert "algorithm_state/iter_001.npz" in kept["1"]  # Q_risk's data, replayed on resume


def test_a_truncated_shard_is_refused_in_one_line_naming_it(grid, tmp_path, monkeypatch,
                                                            capsys):
    """The new user's case: a run cut back, its last committed shard cut to half its size,
    resumed through the CLI: not zipfile.BadZipFile's traceback but one line, exit 2."""
    base = tmp_path / "results"
    run = copy_run(grid, base / "smoke")
    cut_back(run, 1)
    shard = run.data / "shard_00000.npz"  # iteration 1's D'
    size = shard.stat().st_size
    shard.write_bytes(shard.read_bytes()[:size // 2])
    before = snapshot(base)
    code, out, err = call_main(monkeypatch, capsys, "run", "--algo", "selective", "--resume",
                               "--results", str(base), *SMOKE)
    assert (code, out) == (2, "")
    assert err.startswith(f"sdagger: error: {shard}: not the file this run wrote at iteration "
                          f"1 (manifest.json records {size} bytes, sha256 ")
    assert f"it has {size // 2} bytes" in err and err.count("\n") == 1, err
    assert snapshot(base) == before


def test_a_truncated_shard_of_a_run_without_a_manifest_is_one_line_too(grid, tmp_path):
    results = tmp_path / "smoke"
    run = copy_run(grid, results)
    cut_back(run, 1)
    run.manifest.unlink()
    shard = run.data / "shard_00000.npz"
    shard.write_bytes(shard.read_bytes()[:shard.stat().st_size // 2])
    with pytest.raises(UserInputError, match=f"^{shard}: not a readable .npz file"):
        Run(load_config(SMOKE, "selective"), 0, results, resume=True).execute(progress=False)


def test_a_checkpoint_of_another_run_is_refused(grid, tmp_path):
    """Another run's pi_1 of the same architecture (DAgger's, on the same D0) put in place of
    Selective's: its digest is not the one recorded."""
    results = tmp_path / "smoke"
    run = copy_run(grid, results)
    other = copy_run(grid, results, "dagger")
    run.done.unlink()
    shutil.copyfile(other.iteration_dir(1) / "policy_0.pt", run.iteration_dir(1) / "policy_0.pt")
    refused(run, results, f"{run.iteration_dir(1) / 'policy_0.pt'}: not the file this run "
            "wrote at iteration 1", "damaged or from another run")


def test_a_file_the_run_did_not_write_is_refused(grid, tmp_path):
    """A second member dropped into a one-policy iteration would make it an ensemble."""
    results = tmp_path / "smoke"
    run = copy_run(grid, results)
    cut_back(run, 1)
    shutil.copyfile(run.iteration_dir(1) / "policy_0.pt", run.iteration_dir(1) / "policy_1.pt")
    refused(run, results, f"{run.iteration_dir(1) / 'policy_1.pt'}: not in manifest.json's "
            "record of iteration 1")


def _digest_of_pi1(recorded: dict) -> None:
    entry = recorded["iterations"]["1"]["iter_001/policy_0.pt"]
    entry["sha256"] = ("0" if entry["sha256"][0] != "0" else "1") + entry["sha256"][1:]


def _record_dropped(recorded: dict) -> None:
    del recorded["iterations"]["1"]


def _since_past_the_rows(recorded: dict) -> None:
    recorded["since"], recorded["iterations"] = 4, {}


def _bytes_a_string(recorded: dict) -> None:
    recorded["iterations"]["0"]["iter_000/policy_0.pt"]["bytes"] = "12"


@pytest.mark.parametrize(("edit", "fragments"), [
    (_digest_of_pi1, ["iter_001/policy_0.pt: not the file this run wrote at iteration 1"]),
    (_record_dropped, ["manifest.json: iterations: no record of iteration 1"]),
    (_since_past_the_rows, ["manifest.json: since: 4 is past iteration 3"]),
    (_bytes_a_string, ["manifest.json: iterations.0.iter_000/policy_0.pt.bytes: '12'"]),
    ("{not json", ["manifest.json: not valid JSON"]),
], ids=["digest", "record_dropped", "since", "bytes_type", "not_json"])
def test_an_edited_manifest_is_refused_naming_the_field(grid, tmp_path, edit, fragments):
    results = tmp_path / "smoke"
    run = copy_run(grid, results)
    run.done.unlink()
    if isinstance(edit, str):
        run.manifest.write_text(edit)
    else:
        recorded = json.loads(run.manifest.read_text())
        edit(recorded)
        run.manifest.write_text(json.dumps(recorded))
    refused(run, results, *fragments)


def test_records_made_before_manifests_resume_and_the_log_says_unverified(grid, tmp_path):
    """A run begun before manifests (none in its folder), cut back after iteration 1: it
    resumes to the uninterrupted run's numbers, its log says iterations 0-1 were not
    verified, and the manifest it starts covers iteration 2 on. The shard of the round it
    redoes, truncated, is dropped unread (it was read, and crashed the resume, before)."""
    results = tmp_path / "smoke"
    run = copy_run(grid, results)
    cut_back(run, 1)
    run.manifest.unlink()
    orphan = run.data / "shard_00001.npz"  # round 2's D', past the last row
    orphan.write_bytes(orphan.read_bytes()[:orphan.stat().st_size // 2])
    resumed = Run(load_config(SMOKE, "selective"), 0, results, resume=True).execute(progress=False)
    reference = json.loads(RunDir.of(grid, "selective", 0).summary.read_text())
    assert summary_metrics(resumed) == summary_metrics(reference)
    assert "iterations 0-1 were written before runs kept a manifest (manifest.json): their " \
        "files are not verified" in run.log.read_text()
    recorded = manifest.read_manifest(run.manifest)
    assert (recorded["since"], sorted(recorded["iterations"])) == (2, ["2"])
    assert manifest.verify(run, 2) == ("iterations 0-1 were written before runs kept a "
                                       "manifest (manifest.json begins at 2): their files are "
                                       "not verified")
