"""The bad-input corpus: every command and every file type the tool reads, each given a bad
input it must refuse in ONE line on stderr (``sdagger: error: ...`` naming the file or field),
with exit code 2, no traceback, and nothing half-written.

The CLI runs in this process (``sdagger_cli.cli.main`` with ``sys.argv`` patched; no
interpreter start per case). The work itself (a run's loop, a compare's jobs, a drive, an
evaluation, a report's figures) is replaced by a sentinel that fails the test, so a case
that slips past the checks fails at once instead of training for minutes. A few cases also
go through a real subprocess, to show the in-process harness sees what a user sees.
"""

from __future__ import annotations

import pickle
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "results" / "v1" / "calibrated" / "paper"  # committed run records
RECORD_FILES = ("DONE", "config.yaml", "iterations.csv", "summary.json")
TRACK = """name: ok
width: 7
start: {x: 0, y: 0, heading_deg: 0}
segments:
  - straight: 100
  - left: {radius: 40, angle_deg: 180}
  - straight: 100
  - left: {radius: 40, angle_deg: 180}
"""
NOISE = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)
"""Warning categories a real process does not print by default."""


class WorkStarted(AssertionError):
    """Raised by the sentinels: bad input got past every check and the work began."""


def _work(*args, **kwargs):
    raise WorkStarted("the work started: the bad input was not refused up front")


class Touch:
    """A pickle whose loading (by an unsafe loader) creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


# ------------------------------------------------------------------------ the fixture files


def _tracks(bad: Path) -> None:
    def write(name: str, text: str) -> None:
        (bad / name).write_text(text)

    (bad / "image.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe\x80\x81")
    write("huge.yaml", TRACK + "# " + "x" * (1 << 20) + "\n")
    write("nested.yaml", "a: " + "[" * 5000 + "]" * 5000 + "\n")
    write("self_alias.yaml", "name: &loop [*loop]\n")
    laughs = 'a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for i in range(1, 10):
        prev, cur = chr(96 + i), chr(97 + i)
        laughs += f"{cur}: &{cur} [{', '.join(['*' + prev] * 9)}]\n"
    write("laughs.yaml", laughs)
    write("merge.yaml", "<<: {name: m}\n" + TRACK.replace("name: ok\n", ""))
    write("duplicate.yaml", TRACK + "width: 9\n")
    write("list.yaml", "- straight: 100\n- left: {radius: 40, angle_deg: 360}\n")
    write("empty.yaml", "")
    write("wide.yaml", TRACK.replace("width: 7", "width: wide"))
    write("start.yaml", TRACK.replace("start: {x: 0, y: 0, heading_deg: 0}", "start: [0, 0]"))
    write("segments_map.yaml", TRACK.split("segments:")[0] + "segments: {straight: 100}\n")
    write("radius_str.yaml", TRACK.replace("radius: 40, angle_deg: 180}\n  - straight",
                                           "radius: forty, angle_deg: 180}\n  - straight"))
    write("spiral.yaml", TRACK.replace("  - straight: 100\n  - left", "  - spiral: 100\n  - left",
                                       1))
    write("python_tag.yaml", f"!!python/object/apply:pathlib.Path.touch [{bad / 'PWNED'}]\n")
    write("bigint.yaml", TRACK.replace("width: 7", "width: " + "9" * 5000))
    write("long.yaml", TRACK.replace("straight: 100", "straight: 1.0e+9"))
    write("tight.yaml", TRACK.replace("radius: 40", "radius: 5"))
    (bad / "a_dir.png").mkdir()
    (bad / "a_file").write_text("not a folder\n")


def _policy():
    from sdagger_cli.config.schema import ModelConfig
    from sdagger_cli.learning.model import MultiTaskNet
    from sdagger_cli.learning.policy import Normalisation, Policy

    model_config = ModelConfig()
    return Policy(MultiTaskNet(model_config, (59, 255)), Normalisation(0.0, 1.0, 10.0, 2.0),
                  model_config, {"note": "a test policy"})


def _checkpoints(bad: Path) -> None:
    import torch

    from sdagger_cli.learning.checkpoint import CHECKPOINT_FORMAT, save_checkpoint

    save_checkpoint(_policy(), bad / "policy.pt")
    good = (bad / "policy.pt").read_bytes()
    payload = torch.load(bad / "policy.pt", weights_only=True)
    (bad / "truncated.pt").write_bytes(good[: len(good) // 2])
    (bad / "empty.pt").write_bytes(b"")
    (bad / "image.pt").write_bytes((bad / "image.yaml").read_bytes())
    torch.save(torch.nn.Linear(2, 2).state_dict(), bad / "linear.pt")
    torch.save({"a": 1}, bad / "foreign_dict.pt")
    with zipfile.ZipFile(bad / "plain.zip.pt", "w") as archive:
        archive.writestr("readme.txt", "a zip, but no torch.save file")
    with open(bad / "pickle.pt", "wb") as handle:  # a raw pickle: torch's legacy format
        pickle.dump(Touch(bad / "PWNED"), handle)
    torch.save({"format": CHECKPOINT_FORMAT, "state_dict": Touch(bad / "PWNED")},
               bad / "pickle_in_zip.pt")
    torch.save({"format": CHECKPOINT_FORMAT}, bad / "tag_only.pt")
    torch.save({**payload, "normalisation": "standard"}, bad / "bad_norm.pt")
    torch.save({**payload, "model_config": {**payload["model_config"], "lstm_hidden": "big"}},
               bad / "bad_model_config.pt")
    state = dict(payload["state_dict"])
    name = next(iter(state))
    torch.save({**payload, "state_dict": {**state, name: torch.zeros(3, 3)}},
               bad / "wrong_shape.pt")
    torch.save({**payload, "state_dict": {k: v for k, v in state.items() if k != name}},
               bad / "missing_key.pt")
    (bad / "no_policies").mkdir()
    (bad / "no_policies" / "notes.txt").write_text("no policy_*.pt here\n")
    (bad / "ensemble").mkdir()
    (bad / "ensemble" / "policy_0.pt").write_bytes(good)
    (bad / "ensemble" / "policy_1.pt").write_bytes(good[:1000])
    # the sanity check: an unsafe loader does run these pickles
    pickle.loads(pickle.dumps(Touch(bad / "unsafe_loader_ran")))
    assert (bad / "unsafe_loader_ran").exists()
    (bad / "unsafe_loader_ran").unlink()


def _replace_cell(path: Path, column: str, line: int, value: str) -> None:
    lines = path.read_text().splitlines()
    index = lines[0].split(",").index(column)
    cells = lines[line].split(",")
    cells[index] = value
    lines[line] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _drop_column(path: Path, column: str) -> None:
    lines = path.read_text().splitlines()
    index = lines[0].split(",").index(column)
    path.write_text("\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != index)
                              for line in lines) + "\n")


def _edit_lines(path: Path, edit) -> None:
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")


def _trees(bad: Path) -> None:
    """Results trees (two finished runs copied from the committed records), each damaged in
    one way: partial, hand-edited, or from another version."""
    def tree(name: str, algos=("bc", "selective")) -> Path:
        out = bad / "trees" / name
        for algo in algos:
            run = out / algo / "seed_0"
            run.mkdir(parents=True)
            for file in RECORD_FILES:
                shutil.copy(RECORDS / algo / "seed_0" / file, run / file)
        return out / "bc" / "seed_0"

    csv = "iterations.csv"
    _drop_column(tree("missing_column") / csv, "queries")
    _replace_cell(tree("not_a_number") / csv, "val_mean_l2", 3, "abc")
    _replace_cell(tree("infinite") / csv, "val_mean_l2", 2, "inf")
    (tree("binary_csv") / csv).write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe\x00")
    (tree("empty_csv") / csv).write_text("")
    _edit_lines(tree("header_only") / csv, lambda lines: lines.__delitem__(slice(1, None)))
    _edit_lines(tree("gap") / csv, lambda lines: lines.__delitem__(3))
    _edit_lines(tree("twice") / csv, lambda lines: lines.append(lines[1]))
    _edit_lines(tree("extra_field") / csv, lambda lines: lines.__setitem__(2, lines[2] + ",7"))
    _edit_lines(tree("renamed_column") / csv,
                lambda lines: lines.__setitem__(0, lines[0].replace("iteration,", "iter,", 1)))
    (tree("csv_is_a_dir") / csv).unlink()
    (bad / "trees" / "csv_is_a_dir" / "bc" / "seed_0" / csv).mkdir()
    (tree("not_json") / "summary.json").write_text('{"algo": "bc", ')
    (tree("json_list") / "summary.json").write_text("[1, 2, 3]\n")
    (tree("json_deep") / "summary.json").write_text("[" * 100000 + "]" * 100000)
    summary = tree("ill_typed_summary") / "summary.json"
    summary.write_text(summary.read_text().replace('"queries_total": 3200',
                                                   '"queries_total": "lots"'))
    summary = tree("future_summary") / "summary.json"
    summary.write_text(summary.read_text().replace('"test_mean_l2": {',
                                                   '"stress": ["v9"], "test_mean_l2": {'))
    (tree("unfinished", algos=("bc",)) / "DONE").unlink()
    states = tree("bad_states") / "iter_001"
    states.mkdir()
    (states / "eval_states.npz").write_bytes(b"PK\x03\x04 not really a zip")
    (bad / "trees" / "no_runs").mkdir()


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    """Every bad file of the corpus, in one folder (never written to by the cases)."""
    folder = tmp_path_factory.mktemp("bad")
    _tracks(folder)
    _checkpoints(folder)
    _trees(folder)
    return folder


# ------------------------------------------------------------------------ the corpus

OUT = "{out}"  # a fresh path per case that must not exist afterwards
BAD = "{bad}"  # the fixture folder
R = ["--results", f"{OUT}/results"]
ROI = "camera.roi_height=50"

CASES = [
    # --- track files: not text, huge, nested, aliases, wrong types, bad geometry
    ("track_image_drive", ["drive", "--track", f"{BAD}/image.yaml"], ["image.yaml", "UTF-8"]),
    ("track_image_show", ["tracks", "show", f"{BAD}/image.yaml", "--out", f"{OUT}/map.png"],
     ["image.yaml", "UTF-8"]),
    ("track_image_eval", ["eval", "--checkpoint", f"{BAD}/policy.pt", "--track",
                          f"{BAD}/image.yaml"], ["image.yaml", "UTF-8"]),
    ("track_image_test_tracks", ["run", "--algo", "bc", *R, "experiment=smoke",
                                 f"loop.test_tracks=[{BAD}/image.yaml]"],
     ["loop.test_tracks", "image.yaml"]),
    ("track_huge", ["drive", "--track", f"{BAD}/huge.yaml"], ["huge.yaml", "too big"]),
    ("track_nested", ["drive", "--track", f"{BAD}/nested.yaml"], ["nested.yaml", "nested"]),
    ("track_self_alias", ["drive", "--track", f"{BAD}/self_alias.yaml"],
     ["self_alias.yaml", "aliases"]),
    ("track_billion_laughs", ["tracks", "show", f"{BAD}/laughs.yaml", "--out", f"{OUT}/m.png"],
     ["laughs.yaml", "aliases"]),
    ("track_merge_key", ["drive", "--track", f"{BAD}/merge.yaml"], ["merge.yaml", "merge"]),
    ("track_duplicate_key", ["drive", "--track", f"{BAD}/duplicate.yaml"],
     ["duplicate.yaml", "duplicate key 'width'"]),
    ("track_top_list", ["drive", "--track", f"{BAD}/list.yaml"], ["list.yaml", "top level"]),
    ("track_empty", ["drive", "--track", f"{BAD}/empty.yaml"], ["empty.yaml", "top level"]),
    ("track_width_type", ["drive", "--track", f"{BAD}/wide.yaml"], ["wide.yaml", "width"]),
    ("track_start_type", ["drive", "--track", f"{BAD}/start.yaml"], ["start.yaml", "start"]),
    ("track_segments_type", ["drive", "--track", f"{BAD}/segments_map.yaml"],
     ["segments_map.yaml", "segments"]),
    ("track_radius_type", ["drive", "--track", f"{BAD}/radius_str.yaml"],
     ["radius_str.yaml", "segments[1].left.radius"]),
    ("track_unknown_kind", ["drive", "--track", f"{BAD}/spiral.yaml"],
     ["spiral.yaml", "segments[0]", "spiral"]),
    ("track_python_tag", ["drive", "--track", f"{BAD}/python_tag.yaml"],
     ["python_tag.yaml", "python/object"]),
    ("track_5000_digits", ["drive", "--track", f"{BAD}/bigint.yaml"], ["bigint.yaml"]),
    ("track_too_long", ["drive", "--track", f"{BAD}/long.yaml"], ["long.yaml", "longer than"]),
    ("track_tight_radius", ["eval", "--checkpoint", f"{BAD}/policy.pt", "--track",
                            f"{BAD}/tight.yaml"], ["tight.yaml", "radius", "minimum"]),
    ("track_is_a_dir", ["drive", "--track", BAD], ["is a directory"]),
    ("track_missing", ["drive", "--track", f"{BAD}/nosuch.yaml"], ["nosuch.yaml", "not found"]),
    ("track_unknown_name", ["drive", "--track", "nosuch"], ["unknown track 'nosuch'"]),
    # --- configs and overrides
    ("preset_unknown", ["run", "--algo", "dagger", *R, "experiment=nosuchpreset"],
     ["experiment/nosuchpreset", "available: default, demo, paper, paper_v2, smoke"]),
    ("group_option_unknown", ["drive", "train=nosuch"],
     ["train/nosuch", "available: default, paper"]),
    ("override_bare_equals", ["run", "--algo", "bc", *R, "="], ["'='", "no key"]),
    ("override_no_equals", ["bench", "a.b"], ["'a.b'", "key=value"]),
    ("override_ill_typed", ["drive", "expert.v_cruise=abc"], ["expert.v_cruise", "abc"]),
    ("override_out_of_range", ["drive", "expert.v_cruise=-1"], ["expert.v_cruise"]),
    ("override_unknown_key", ["run", "--algo", "bc", *R, "nosuch.key=1"], ["nosuch.key"]),
    ("override_zero_iterations", ["run", "--algo", "bc", *R, "loop.iterations=0"],
     ["loop.iterations"]),
    ("override_unknown_param", ["run", "--algo", "dagger", *R, "+algo.bogus=1"],
     ["bogus", "dagger"]),
    ("override_unparsable", ["compare", "--algos", "bc", *R, "expert.v_cruise=[1"],
     ["expert.v_cruise=[1"]),
    ("override_bad_interpolation", ["run", "--algo", "bc", *R, "expert.v_cruise=${oops}"],
     ["expert.v_cruise", "oops"]),
    ("algorithm_unknown", ["run", "--algo", "nosuch", *R], ["unknown algorithm 'nosuch'"]),
    ("test_track_unknown", ["run", "--algo", "bc", *R, "experiment=smoke",
                            "loop.test_tracks=[nosuch]"], ["loop.test_tracks", "nosuch"]),
    ("compare_test_track_unknown", ["compare", "--algos", "bc,dagger", *R, "experiment=smoke",
                                    "loop.test_tracks=[test1,nosuch]"],
     ["loop.test_tracks", "nosuch"]),
    ("demo_override_ill_typed", ["demo", *R, "expert.v_cruise=abc"], ["expert.v_cruise"]),
    ("demo_stress_track_unknown", ["demo", *R, "loop.stress_tracks=[nosuch]"],
     ["loop.stress_tracks", "nosuch"]),
    # --- options and commands
    ("option_seconds_infinite", ["drive", "--seconds", "inf"], ["--seconds"]),
    ("option_unknown", ["drive", "--bogus"], ["drive", "--bogus"]),
    ("option_missing", ["eval"], ["eval", "--checkpoint"]),
    ("option_out_of_range", ["compare", "--seeds", "0", *R], ["--seeds"]),
    ("option_negative_seed", ["run", "--algo", "bc", "--seed", "-1", *R], ["--seed"]),
    ("option_executor", ["compare", "--algos", "bc", "--executor", "dask", *R,
                         "experiment=smoke"], ["--executor", "dask"]),
    ("command_unknown", ["nosuchcommand"], ["nosuchcommand"]),
    # --- output paths and folders
    ("video_suffix", ["drive", "--video", f"{OUT}/drive.avi"], ["--video", ".mp4"]),
    ("video_through_a_file", ["drive", "--video", f"{BAD}/a_file/drive.mp4"],
     ["--video", "a_file", "is a file"]),
    ("map_is_a_dir", ["tracks", "show", "train", "--out", f"{BAD}/a_dir.png"],
     ["--out", "a_dir.png", "is a directory"]),
    ("results_is_a_file", ["run", "--algo", "bc", "--results", f"{BAD}/a_file"],
     ["--results", "a_file", "is a file"]),
    ("results_through_a_file", ["compare", "--algos", "bc", "--results", f"{BAD}/a_file/sub"],
     ["--results", "a_file", "is a file"]),
    ("results_read_only", ["demo", *R], ["--results", "not writable"]),
    ("results_config_first", ["run", "--algo", "bc", "--results", f"{OUT}/new/dir",
                              "expert.v_cruise=abc"], ["expert.v_cruise"]),
    ("checkpoint_missing", ["eval", "--checkpoint", f"{BAD}/nosuch.pt"], ["nosuch.pt"]),
    ("policy_missing", ["drive", "--policy", f"{BAD}/nosuch.pt"], ["--policy", "nosuch.pt"]),
    # --- checkpoints: truncated, foreign, pickles that must not run, ill-formed
    ("ckpt_truncated", ["eval", "--checkpoint", f"{BAD}/truncated.pt"],
     ["truncated.pt", "corrupt or truncated"]),
    ("ckpt_empty", ["eval", "--checkpoint", f"{BAD}/empty.pt"], ["empty.pt", "empty"]),
    ("ckpt_image", ["eval", "--checkpoint", f"{BAD}/image.pt"],
     ["image.pt", "not an sdagger checkpoint"]),
    ("ckpt_foreign_state_dict", ["eval", "--checkpoint", f"{BAD}/linear.pt"],
     ["linear.pt", "not an sdagger checkpoint"]),
    ("ckpt_foreign_dict", ["drive", "--policy", f"{BAD}/foreign_dict.pt"],
     ["foreign_dict.pt", "not an sdagger checkpoint"]),
    ("ckpt_plain_zip", ["eval", "--checkpoint", f"{BAD}/plain.zip.pt"],
     ["plain.zip.pt", "not an sdagger checkpoint"]),
    ("ckpt_raw_pickle", ["eval", "--checkpoint", f"{BAD}/pickle.pt"],
     ["pickle.pt", "not an sdagger checkpoint"]),
    ("ckpt_pickle_in_zip", ["drive", "--policy", f"{BAD}/pickle_in_zip.pt"],
     ["pickle_in_zip.pt", "not an sdagger checkpoint"]),
    ("ckpt_no_policies", ["eval", "--checkpoint", f"{BAD}/no_policies"],
     ["no_policies", "policy_*.pt"]),
    ("ckpt_tag_only", ["eval", "--checkpoint", f"{BAD}/tag_only.pt"],
     ["tag_only.pt", "state_dict"]),
    ("ckpt_bad_normalisation", ["eval", "--checkpoint", f"{BAD}/bad_norm.pt"],
     ["bad_norm.pt", "normalisation"]),
    ("ckpt_bad_model_config", ["eval", "--checkpoint", f"{BAD}/bad_model_config.pt"],
     ["bad_model_config.pt", "model_config", "lstm_hidden"]),
    ("ckpt_wrong_shape", ["eval", "--checkpoint", f"{BAD}/wrong_shape.pt"],
     ["wrong_shape.pt", "does not fit the model"]),
    ("ckpt_missing_tensor", ["eval", "--checkpoint", f"{BAD}/missing_key.pt"],
     ["missing_key.pt", "does not fit the model", "missing"]),
    ("ckpt_bad_ensemble_member", ["drive", "--policy", f"{BAD}/ensemble"],
     ["policy_1.pt", "corrupt or truncated"]),
    ("ckpt_other_camera", ["eval", "--checkpoint", f"{BAD}/policy.pt", ROI],
     ["policy.pt", "camera ROI"]),
    # --- results trees for `sdagger report`: partial, hand-edited, another version
    ("report_missing_column", ["report", f"{BAD}/trees/missing_column"],
     ["missing_column/bc/seed_0/iterations.csv", "queries"]),
    ("report_not_a_number", ["report", f"{BAD}/trees/not_a_number"],
     ["not_a_number/bc/seed_0/iterations.csv", "line 4", "val_mean_l2", "abc"]),
    ("report_infinite", ["report", f"{BAD}/trees/infinite"], ["iterations.csv", "finite"]),
    ("report_binary_csv", ["report", f"{BAD}/trees/binary_csv"],
     ["binary_csv/bc/seed_0/iterations.csv", "not UTF-8"]),
    ("report_empty_csv", ["report", f"{BAD}/trees/empty_csv"], ["iterations.csv", "empty"]),
    ("report_header_only", ["report", f"{BAD}/trees/header_only"],
     ["iterations.csv", "no iteration rows"]),
    ("report_gap", ["report", f"{BAD}/trees/gap"], ["iterations.csv", "no row for iteration 2"]),
    ("report_twice", ["report", f"{BAD}/trees/twice"], ["iterations.csv", "appears twice"]),
    ("report_extra_field", ["report", f"{BAD}/trees/extra_field"],
     ["iterations.csv", "wrong number of fields"]),
    ("report_renamed_column", ["report", f"{BAD}/trees/renamed_column"],
     ["iterations.csv", "no column iteration"]),
    ("report_csv_is_a_dir", ["report", f"{BAD}/trees/csv_is_a_dir"],
     ["iterations.csv", "is a directory"]),
    ("report_not_json", ["report", f"{BAD}/trees/not_json"], ["summary.json", "not valid JSON"]),
    ("report_json_list", ["report", f"{BAD}/trees/json_list"], ["summary.json", "array"]),
    ("report_json_deep", ["report", f"{BAD}/trees/json_deep"], ["summary.json", "nested"]),
    ("report_ill_typed_summary", ["report", f"{BAD}/trees/ill_typed_summary"],
     ["summary.json", "queries_total"]),
    ("report_future_summary", ["report", f"{BAD}/trees/future_summary"],
     ["summary.json", "stress"]),
    ("report_unfinished", ["report", f"{BAD}/trees/unfinished"], ["bc/seed_0", "unfinished"]),
    ("report_bad_states", ["report", f"{BAD}/trees/bad_states"],
     ["iter_001/eval_states.npz"]),
    ("report_no_runs", ["report", f"{BAD}/trees/no_runs"], ["no runs in"]),
    ("report_missing_dir", ["report", f"{OUT}/nosuch"], ["nosuch", "does not exist"]),
    ("report_a_file", ["report", f"{BAD}/a_file"], ["a_file", "is a file"]),
]


def _snapshot(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_size if p.is_file() else -1
            for p in folder.rglob("*")}


def call_main(monkeypatch, capsys, args: list[str]) -> tuple[int, str, str, list[str]]:
    """``sdagger args`` in this process: (exit code, stdout, stderr, warnings a real process
    would have printed)."""
    from sdagger_cli.cli import main

    monkeypatch.setattr(sys, "argv", ["sdagger", *args])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(SystemExit) as exited:
            main()
    out, err = capsys.readouterr()
    shown = [str(w.message) for w in caught if not issubclass(w.category, NOISE)]
    return exited.value.code or 0, out, err, shown


@pytest.fixture
def sentinels(monkeypatch):
    """The work of every command replaced: reaching it means the input was not refused.

    Every module of the package is imported first, so that none binds a sentinel by name
    (``from ... import evaluate_closed_loop``) and keeps it for the tests after this one."""
    import importlib
    import pkgutil

    import sdagger_cli

    for module in pkgutil.walk_packages(sdagger_cli.__path__, "sdagger_cli."):
        if not module.name.endswith("__main__"):  # that one runs the CLI
            importlib.import_module(module.name)

    import sdagger_cli.learning.evaluate as evaluate
    import sdagger_cli.report.build as build
    import sdagger_cli.runs.grid as grid
    import sdagger_cli.runs.loop as loop
    import sdagger_cli.tools.bench as bench
    import sdagger_cli.tools.demo as demo
    import sdagger_cli.tools.drive as drive
    import sdagger_cli.tools.viz as viz

    for module, name in ((loop.Run, "_run"), (grid, "compare"), (demo, "run_demo"),
                         (drive, "drive"), (evaluate, "evaluate_closed_loop"),
                         (viz, "save_track_figure"), (bench, "run_bench"),
                         (build, "write_report")):
        monkeypatch.setattr(module, name, _work)


def _fill(args: list[str], bad: Path, out: Path) -> list[str]:
    return [a.replace(OUT, str(out)).replace(BAD, str(bad)) for a in args]


def test_the_corpus_is_large_and_names_are_unique():
    assert len(CASES) >= 40
    assert len({case[0] for case in CASES}) == len(CASES)


@pytest.mark.parametrize(("case", "args", "fragments"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_written(bad, tmp_path, monkeypatch, capsys,
                                                      sentinels, case, args, fragments):
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # a command without --results would write results/ here
    if case == "results_read_only":  # root writes anywhere: make the folder above read-only
        import sdagger_cli.outputs as outputs

        real = outputs.os.access
        monkeypatch.setattr(outputs.os, "access", lambda path, mode: False
                            if Path(path) == tmp_path else real(path, mode))
    before = _snapshot(bad)
    code, stdout, stderr, shown = call_main(monkeypatch, capsys, _fill(args, bad, out))
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, (stdout, stderr)
    assert len(lines) == 1 and lines[0].startswith("sdagger: error: "), stderr
    assert "Traceback" not in stdout + stderr
    assert stdout == ""
    assert not shown, shown  # a real process would print these warnings on stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert not out.exists(), sorted(str(p) for p in out.rglob("*"))
    assert list(cwd.iterdir()) == []
    assert _snapshot(bad) == before  # nothing written beside the bad files (no report/)
    assert not (bad / "PWNED").exists(), "a pickle or YAML tag ran code"


# ------------------------------------------------------------------------ real processes

IN_A_SUBPROCESS = ["track_image_show", "ckpt_pickle_in_zip"]


def sdagger(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdagger_cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize("case", IN_A_SUBPROCESS)
def test_a_real_process_prints_what_the_harness_sees(bad, tmp_path, monkeypatch, capsys, case):
    """No sentinels and no warning capture here: the real entry point, stderr as a user sees
    it, the same line as in this process."""
    _, args, fragments = next(c for c in CASES if c[0] == case)
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    cwd.mkdir()
    result = sdagger(_fill(args, bad, out), cwd)
    assert result.returncode == 2, result.stderr
    assert result.stdout == "" and "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("sdagger: error: "), result.stderr
    for fragment in fragments:
        assert fragment in lines[0]
    monkeypatch.chdir(cwd)
    code, _, err, _ = call_main(monkeypatch, capsys, _fill(args, bad, out))
    assert (code, err.strip()) == (2, lines[0])
    assert not out.exists() and list(cwd.iterdir()) == []
    assert not (bad / "PWNED").exists()


def test_a_bad_test_track_fails_before_the_run_and_writes_nothing(tmp_path, monkeypatch,
                                                                   capsys):
    """`loop.test_tracks` is resolved before the first sample: in a real process (nothing
    patched) no run directory and no _shared/ are made; in this one, the loop's work and the
    shared start (D0, pi_0) are never called."""
    import sdagger_cli.runs.loop as loop

    results = tmp_path / "results"
    results.mkdir()
    args = ["run", "--algo", "selective", "experiment=smoke", "loop.test_tracks=[test1,nosuch]",
            "--results", str(results)]
    result = sdagger(args, tmp_path)
    assert result.returncode == 2, result.stderr
    line = result.stderr.strip()
    assert line.startswith("sdagger: error: ") and "\n" not in line, result.stderr
    assert "loop.test_tracks" in line and "unknown track 'nosuch'" in line
    assert list(results.iterdir()) == []
    monkeypatch.setattr(loop.Run, "_run", _work)
    monkeypatch.setattr(loop, "shared_start", _work)
    monkeypatch.chdir(tmp_path)
    code, _, err, _ = call_main(monkeypatch, capsys, args)
    assert (code, err.strip()) == (2, line)
    assert list(results.iterdir()) == []


# ------------------------------------------------------------------------ the environment

@pytest.mark.parametrize("args", [["algos"], ["run", "--algo", "bc", *R, "experiment=smoke"]],
                         ids=["algos", "run"])
def test_a_bad_environment_value_is_refused_in_one_line_listing_the_accepted(
        tmp_path, monkeypatch, capsys, sentinels, args):
    """SDAGGER_KERNELS is checked as an override is: a value it does not take is one line
    that lists the ones it does, before any command does anything."""
    from sdagger_cli import KERNELS_CHOICES
    from sdagger_cli.config.load import load_config
    from sdagger_cli.errors import UserInputError

    out = tmp_path / "out"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SDAGGER_KERNELS", "bogus")
    code, stdout, stderr, _ = call_main(monkeypatch, capsys, _fill(args, tmp_path, out))
    assert (code, stdout) == (2, "")
    assert stderr == ("sdagger: error: environment: SDAGGER_KERNELS='bogus' is not one of "
                      f"{', '.join(KERNELS_CHOICES)} (unset means avx2)\n")
    assert not out.exists()
    with pytest.raises(UserInputError, match="SDAGGER_KERNELS='bogus'"):  # the API's door
        load_config(["experiment=smoke"])
    for accepted in (*KERNELS_CHOICES, ""):
        monkeypatch.setenv("SDAGGER_KERNELS", accepted)
        assert load_config(["experiment=smoke"]).experiment == "smoke"
