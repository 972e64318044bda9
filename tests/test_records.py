"""Hostile run records: every field of iterations.csv, summary.json, config.yaml and the
evaluation states is checked by the one schema (runs.records) before `sdagger report` writes a
file; a killed write's temporary file is removed by the next write into its folder; a learner
folder holds exactly its members.

Each hostile case starts from a valid tree written by the runner's own writers
(test_report.write_run), damages one field, and asserts: one `sdagger: error:` line naming the
file and the field, exit code 2, no traceback, nothing written.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import call_main
from sdagger_cli.algorithms import available
from sdagger_cli.config.schema import PROTOCOL_VERSION
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import TEMP_NAME, atomic_write, atomic_write_text
from sdagger_cli.report.build import write_report
from sdagger_cli.runs import records
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir
from test_report import write_run, write_states

SEEDS = {"selective": (0, 1), "bc": (0,)}
RUN = ("selective", 1)
"""The run each case damages."""


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Path:
    """A finished, valid tree: Selective SafeDAgger seeds 0 and 1, BC seed 0."""
    root = tmp_path_factory.mktemp("valid") / "tree"
    rng = np.random.default_rng(21)
    for algo, seeds in SEEDS.items():
        for seed in seeds:
            write_run(root, algo, seed, rng)
    return root


def _json(edit: Callable[[dict], None]) -> Callable[[RunDir], Path]:
    def damage(run: RunDir) -> Path:
        summary = json.loads(run.summary.read_text())
        edit(summary)
        run.summary.write_text(json.dumps(summary))
        return run.summary
    return damage


def _text(which: str, edit: Callable[[str], str]) -> Callable[[RunDir], Path]:
    def damage(run: RunDir) -> Path:
        path = getattr(run, which)
        path.write_text(edit(path.read_text()))
        return path
    return damage


def _cell(column: str, row: int, value: str) -> Callable[[RunDir], Path]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        header = lines[0].split(",")
        cells = lines[row + 1].split(",")
        cells[header.index(column)] = value
        lines[row + 1] = ",".join(cells)
        return "\n".join(lines) + "\n"
    return _text("iterations", edit)


def _lines(edit: Callable[[list[str]], None]) -> Callable[[RunDir], Path]:
    def change(text: str) -> str:
        lines = text.splitlines()
        edit(lines)
        return "\n".join(lines) + "\n"
    return _text("iterations", change)


def _config(edit: Callable[[dict], None], run: tuple[str, int] | None = None):
    def damage(own: RunDir) -> Path:
        target = RunDir.of(own.path.parents[1], *run) if run else own
        config = yaml.safe_load(target.config.read_text())
        edit(config)
        target.config.write_text(yaml.safe_dump(config, sort_keys=False))
        return target.config
    return damage


def _states(edit: Callable[[dict], None]) -> Callable[[RunDir], Path]:
    def damage(run: RunDir) -> Path:
        path = run.eval_states(2)
        with np.load(path) as data:
            arrays = {key: data[key].copy() for key in data.files}
        edit(arrays)
        np.savez(path, **arrays)
        return path
    return damage


def _replace(run: RunDir, path: Path, make: Callable[[Path], None]) -> Path:
    path.unlink()
    make(path)
    return path


def _set(*keys_value):
    *keys, value = keys_value

    def edit(tree: dict) -> None:
        for key in keys[:-1]:
            tree = tree[key]
        tree[keys[-1]] = value
    return edit


def _best_elsewhere(run: RunDir) -> Path:
    """A best_iteration (and its val l2) that is a row, but not the lowest val_mean_l2."""
    summary = json.loads(run.summary.read_text())
    other = next(row for row in records.read_iterations(run.iterations)
                 if row.iteration != summary["best_iteration"])
    summary["best_iteration"], summary["best_val_mean_l2"] = other.iteration, other.val_mean_l2
    run.summary.write_text(json.dumps(summary))
    return run.summary


def _count_plus_one(summary: dict) -> None:
    summary["test"]["test1"]["per_class"]["LL"]["count"] += 1


def _no_stress(summary: dict) -> None:
    del summary["stress"]


def _no_track(summary: dict) -> None:
    del summary["test"]["test3"], summary["test_mean_l2"]["test3"]


def _no_key(key: str):
    def edit(summary: dict) -> None:
        del summary[key]
    return edit


def _row_zero_queries(lines: list[str]) -> None:
    header = lines[0].split(",")
    cells = lines[1].split(",")
    for column in ("queries", "queries_safe", "queries_true_safe"):
        cells[header.index(column)] = "5"
    lines[1] = ",".join(cells)


def _shrink_dataset(lines: list[str]) -> None:
    header = lines[0].split(",")
    cells = lines[3].split(",")
    cells[header.index("dataset_size")] = "1"
    lines[3] = ",".join(cells)


def _extra_column(lines: list[str]) -> None:
    lines[0] += ",bonus"
    for i in range(1, len(lines)):
        lines[i] += ",1"


def _twice_column(lines: list[str]) -> None:
    lines[0] = lines[0].replace(",wall_s,", ",queries,", 1)


CASES = [
    # --- summary.json: types, finiteness, ranges, keys
    ("test_string", _json(_set("test", "test1", "mean_l2", "abc")), "summary.json",
     "test.test1.mean_l2"),
    ("test_list", _json(_set("test", "test2", "unsafe_share", [1, 2])), "summary.json",
     "test.test2.unsafe_share"),
    ("test_not_object", _json(_set("test", "test1", "per_class", "none")), "summary.json",
     "test.test1.per_class"),
    ("nan_l2", _json(_set("test_mean_l2", "test1", float("nan"))), "summary.json",
     "test_mean_l2.test1"),
    ("infinite_l2", _json(_set("test_mean_l2", "test2", float("inf"))), "summary.json",
     "test_mean_l2.test2"),
    ("overflowing_l2", _text("summary", lambda t: t.replace('"wall_s": 12.5', '"wall_s": 1e999')),
     "summary.json", "wall_s"),
    ("best_out_of_run", _json(_set("best_iteration", 99)), "summary.json", "best_iteration"),
    ("best_bool", _json(_set("best_iteration", True)), "summary.json", "best_iteration"),
    ("best_not_lowest", _best_elsewhere, "summary.json", "best_iteration"),
    ("selection_not_its_rule", _json(_set("selections", "last", "iteration", 0)),
     "summary.json", "selections.last.iteration"),
    ("select_not_the_configs", _json(_set("select", "last")), "summary.json", "select"),
    ("selection_l2_disagrees", _json(_set("selections", "closed_loop", "test_mean_l2", "test2",
                                          0.123457)),
     "summary.json", "selections.closed_loop.test_mean_l2.test2"),
    ("headline_not_the_selected", _json(_set("selections", "validation", "test", "test1",
                                             "mean_abs_lateral_m", 9.5)),
     "summary.json", "selections.validation.test"),
    ("selection_missing_rule", _json(lambda s: s["selections"].pop("last")), "summary.json",
     "selections' rules"),
    ("negative_total", _json(_set("queries_total", -5)), "summary.json", "queries_total"),
    ("huge_total", _json(_set("queries_total", 10**30)), "summary.json", "queries_total"),
    ("float_total", _json(_set("queries_total", 96.5)), "summary.json", "queries_total"),
    ("total_not_sum", _json(_set("queries_total", 95)), "summary.json", "queries_total"),
    ("per_iteration_text", _json(_set("queries_per_iteration", "lots")), "summary.json",
     "queries_per_iteration"),
    ("missing_key", _json(_no_key("handovers_total")), "summary.json", "handovers_total"),
    ("extra_key", _json(_set("bonus", 1)), "summary.json", "bonus"),
    ("duplicate_key", _text("summary", lambda t: t.replace('"algo":', '"seed": 1, "algo":', 1)),
     "summary.json", "'seed' appears twice"),
    ("truncated_json", _text("summary", lambda t: t[: len(t) // 2]), "summary.json",
     "not valid JSON"),
    ("empty_json", _text("summary", lambda t: ""), "summary.json", "not valid JSON"),
    ("summary_dir", lambda run: _replace(run, run.summary, Path.mkdir), "summary.json",
     "directory"),
    ("summary_device", lambda run: _replace(run, run.summary,
                                            lambda p: p.symlink_to("/dev/zero")),
     "summary.json", "regular file"),
    ("class_counts", _json(_count_plus_one), "summary.json", "per_class"),
    ("n_within", _json(_set("test", "test1", "per_class", "HL", "n_within", 10**6)),
     "summary.json", "n_within"),
    ("auroc_range", _json(_set("test", "test3", "detector", "auroc", 1.5)), "summary.json",
     "test.test3.detector.auroc"),
    ("other_algo", _json(_set("algo", "dagger")), "summary.json", "algo"),
    ("other_seed", _json(_set("seed", 0)), "summary.json", "seed"),
    ("no_stress", _json(_no_stress), "summary.json", "stress"),
    ("missing_track", _json(_no_track), "summary.json", "tracks"),
    ("l2_disagrees", _json(_set("test_mean_l2", "test1", 0.123457)), "summary.json",
     "test_mean_l2.test1"),
    ("capped_list", _json(_set("capped_iterations", [2])), "summary.json", "capped_iterations"),
    ("budget_text", _json(_set("budget_spent", "yes")), "summary.json", "budget_spent"),
    ("control_name", _json(_set("protocol", "paper\nsdagger: error: fake")), "summary.json",
     "protocol"),
    # --- iterations.csv
    ("nan_cell", _cell("val_mean_l2", 2, "nan"), "iterations.csv", "val_mean_l2"),
    ("negative_count", _cell("rollout_steps", 1, "-3"), "iterations.csv", "rollout_steps"),
    ("huge_cell", _cell("dataset_size", 2, "1e300"), "iterations.csv", "dataset_size"),
    ("share_range", _cell("eval_unsafe_share", 1, "1.5"), "iterations.csv",
     "eval_unsafe_share"),
    ("class_sum", _cell("queries_true_LL", 2, "999"), "iterations.csv", "queries_true_"),
    ("bool_two", _cell("capped", 2, "2"), "iterations.csv", "capped"),
    ("over_budget", _cell("queries", 1, "999"), "iterations.csv", "queries"),
    ("own_drive_over_budget", _cell("detector_labels", 1, "5"), "iterations.csv",
     "detector_labels"),
    ("not_a_class", _cell("dominant", 2, "LL;XX"), "iterations.csv", "dominant"),
    ("extra_column", _lines(_extra_column), "iterations.csv", "bonus"),
    ("column_twice", _lines(_twice_column), "iterations.csv", "queries"),
    ("rows_swapped", _lines(lambda ls: ls.__setitem__(slice(2, 4), ls[3:1:-1])),
     "iterations.csv", "out of order"),
    ("row_twice", _lines(lambda ls: ls.insert(2, ls[2])), "iterations.csv", "appears twice"),
    ("rows_short", _lines(lambda ls: ls.pop()), "iterations.csv", "loop.iterations"),
    ("row_zero_queries", _lines(_row_zero_queries), "iterations.csv", "row 0"),
    ("dataset_shrinks", _lines(_shrink_dataset), "iterations.csv", "dataset_size"),
    ("csv_empty", _text("iterations", lambda t: ""), "iterations.csv", "empty CSV"),
    ("csv_binary", lambda run: (run.iterations.write_bytes(b"\xff\xfe\x00iteration"),
                                run.iterations)[1], "iterations.csv", "UTF-8"),
    # --- config.yaml
    ("seeds_differ", _config(_set("train", "lr", 0.5)), "config.yaml", "train.lr"),
    ("protocol_versions",
     _config(_set("protocol_version", PROTOCOL_VERSION + 1), run=("bc", 0)),
     "config.yaml", "protocol_version"),
    ("bad_version", _config(_set("protocol_version", "two")), "config.yaml",
     "protocol_version"),
    ("config_not_yaml", _text("config", lambda t: "loop: [unclosed\n"), "config.yaml",
     "YAML"),
    ("config_list", _text("config", lambda t: "- 1\n- 2\n"), "config.yaml", "mapping"),
    ("config_alias", _text("config", lambda t: t + "bomb: &a [1, 2]\nmore: [*a, *a]\n"),
     "config.yaml", "aliases"),
    ("config_empty", _text("config", lambda t: ""), "config.yaml", "mapping"),
    ("config_no_iterations", _config(lambda c: c["loop"].pop("iterations")), "config.yaml",
     "loop.iterations"),
    # --- the evaluation states
    ("states_nan", _states(lambda a: a.update(x=np.full_like(a["x"], np.nan))),
     "eval_states.npz", "finite"),
    ("states_short", _states(lambda a: a.update({k: v[:-1] for k, v in a.items()})),
     "eval_states.npz", "eval.samples"),
    ("states_not_bool", _states(lambda a: a.update(unsafe=np.full(a["x"].shape, 2))),
     "eval_states.npz", "0 or 1"),
    ("states_other_share", _states(lambda a: a.update(unsafe=np.ones_like(a["unsafe"]))),
     "eval_states.npz", "eval_unsafe_share"),
]


def _snapshot(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.lstat().st_size for p in root.rglob("*")}


@pytest.mark.parametrize("damage, file, field", [case[1:] for case in CASES],
                         ids=[case[0] for case in CASES])
def test_a_damaged_record_is_one_line_naming_file_and_field_and_nothing_is_written(
        valid, tmp_path, monkeypatch, capsys, damage, file, field):
    root = tmp_path / "tree"
    shutil.copytree(valid, root, symlinks=True)
    bad = damage(RunDir.of(root, *RUN))
    assert bad.name == file
    before = _snapshot(root)
    code, out, err = call_main(monkeypatch, capsys, "report", str(root))
    assert code == 2, (out, err)
    assert err.startswith("sdagger: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and out == ""
    assert str(bad) in err and field in err, err
    if os.environ.get("SHOW_ERRORS"):
        print(err.replace(str(root), "<root>"), end="")
    assert not (root / "report").exists()
    assert _snapshot(root) == before


def test_seeds_made_with_other_iterations_are_refused_naming_the_key(tmp_path, monkeypatch,
                                                                     capsys):
    """Two seeds of one algorithm, loop.iterations 2 and 5: never averaged."""
    root = tmp_path / "tree"
    rng = np.random.default_rng(4)
    write_run(root, "safedagger", 0, rng, last=2)
    write_run(root, "safedagger", 1, rng, last=5)
    code, _, err = call_main(monkeypatch, capsys, "report", str(root))
    assert code == 2 and err.count("\n") == 1
    assert "safedagger" in err and "loop.iterations (2 -> 5)" in err
    assert str(RunDir.of(root, "safedagger", 1).config) in err
    assert not (root / "report").exists()


def test_seed_and_a_missing_protocol_version_are_not_differences(valid, tmp_path):
    """The recorded seed differs by seed; a config.yaml without protocol_version is
    version 1: the report goes on."""
    root = tmp_path / "tree"
    shutil.copytree(valid, root)
    for algo, seeds in SEEDS.items():
        for seed in seeds:
            path = RunDir.of(root, algo, seed).config
            config = yaml.safe_load(path.read_text())
            config["seed"] = seed
            if seed == 1:
                config["protocol_version"] = 1
            else:
                config.pop("protocol_version", None)
            path.write_text(yaml.safe_dump(config))
    result = write_report(root, progress=False, tables_only=True)
    assert result.complete and result.runs == {"selective": [0, 1], "bc": [0]}


def test_a_byte_order_mark_is_no_column_name(valid, tmp_path):
    root = tmp_path / "tree"
    shutil.copytree(valid, root)
    path = RunDir.of(root, *RUN).iterations
    rows = records.read_iterations(path)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert records.read_iterations(path) == rows
    assert write_report(root, progress=False, tables_only=True).complete


def test_the_writer_refuses_what_the_reader_would(tmp_path):
    """One schema: rows or a summary the report would refuse are never written."""
    root = tmp_path / "tree"
    write_run(root, "bc", 0, np.random.default_rng(0))
    run = RunDir.of(root, "bc", 0)
    rows = records.read_iterations(run.iterations)
    rows[1].queries_by_class["LL"] += 1
    with pytest.raises(records.RecordInvalid, match="queries_<class> sum to"):
        records.write_iterations(run.iterations, rows)
    rows[1].queries_by_class["LL"] -= 1
    summary = json.loads(run.summary.read_text())
    facts = records.run_facts(yaml.safe_load(run.config.read_text()), "config")
    for key, value in (("best_iteration", 99), ("test_mean_l2", {"test1": float("nan")})):
        with pytest.raises(records.RecordInvalid, match=key):
            records.write_summary(tmp_path / "summary.json", summary | {key: value}, rows, facts,
                                  "bc", 0)
    assert not (tmp_path / "summary.json").exists()
    assert records.read_iterations(run.iterations) == rows  # untouched


def test_a_readme_that_is_not_utf8_is_one_line(valid, tmp_path, monkeypatch, capsys):
    root = tmp_path / "tree"
    shutil.copytree(valid, root)
    readme = tmp_path / "README.md"
    readme.write_bytes(b"# Title \xff\xfe\n")
    code, _, err = call_main(monkeypatch, capsys, "report", str(root), "--readme", str(readme))
    assert code == 2 and err.count("\n") == 1 and str(readme) in err and "UTF-8" in err
    assert not (root / "report").exists()


def test_the_committed_records_pass_the_schema():
    """Every committed finished run, alone and against its config (the report tests check
    the folders together)."""
    from sdagger_cli.report.read import read_run

    runs = sorted(done for done in Path(__file__).resolve().parents[1].glob(
        "results/**/seed_*/DONE") if "_shared" not in done.parts)  # a local shared start
    assert runs
    for done in runs:
        read_run(RunDir(done.parent))


# ------------------------------------------------------------------ stale temp files


KILLED_WRITE = """
import os, signal, sys
from pathlib import Path
from sdagger_cli.io import atomic_write

def write(tmp):
    tmp.write_bytes(b"half a figure")
    os.kill(os.getpid(), signal.SIGKILL)

atomic_write(Path(sys.argv[1]), write)
"""


def test_a_killed_writes_temp_file_is_removed_by_the_next_write_into_its_folder(valid,
                                                                              tmp_path):
    root = tmp_path / "tree"
    shutil.copytree(valid, root)
    report = root / "report"
    report.mkdir()
    killed = subprocess.run([sys.executable, "-c", KILLED_WRITE, str(report / "convergence.png")],
                            env=os.environ | {"PYTHONPATH": os.pathsep.join(sys.path)})
    assert killed.returncode == -signal.SIGKILL
    stale = [p for p in report.iterdir() if TEMP_NAME.match(p.name)]
    assert len(stale) == 1 and stale[0].name.startswith(".convergence.sdagger-")
    assert stale[0].suffix == ".png" and stale[0].read_bytes() == b"half a figure"
    keep = report / ".env.template"  # a user's hidden file (not named like ours) stays
    keep.write_text("mine")
    write_report(root, progress=False, tables_only=True)  # no figure: the tables' writes clear it
    assert not any(TEMP_NAME.match(p.name) for p in report.iterdir())
    assert keep.read_text() == "mine"


def test_a_temp_file_being_written_is_not_stale(tmp_path):
    """Another write into the folder while one is under way leaves its temp file alone (its
    writer holds the lock), and both land."""
    seen = []

    def write(tmp: Path) -> None:
        tmp.write_text("partial")
        atomic_write_text(tmp_path / "other.txt", "other")
        seen.append(tmp.exists())
        tmp.write_text("whole")

    atomic_write(tmp_path / "a.txt", write)
    assert seen == [True]
    assert (tmp_path / "a.txt").read_text() == "whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "other.txt"]


# ------------------------------------------------------------------ best/ strictness


@pytest.mark.parametrize("names, fragment", [
    (["policy_0.pt", "policy_0 copy.pt"], "'policy_0 copy.pt'"),
    (["policy_0.pt", "policy_2.pt"], "no policy_1.pt"),
    (["policy_0.pt", "notes.txt"], "'notes.txt'"),
    (["policy_0.pt", ".policy_1.ab12cd34.pt"], "'.policy_1.ab12cd34.pt'"),
    (["policy_00.pt"], "'policy_00.pt'"),
    ([], "no policy_*.pt"),
])
def test_a_learner_folder_holds_exactly_its_members(tmp_path, names, fragment):
    from sdagger_cli.config.schema import Config
    from sdagger_cli.learning.checkpoint import load_learner

    best = tmp_path / "best"
    best.mkdir()
    for name in names:
        (best / name).write_bytes(b"")  # refused by name, before any is read
    with pytest.raises(UserInputError) as caught:
        load_learner(best, Config())
    message = str(caught.value)
    assert "\n" not in message and str(best) in message and fragment in message


def test_a_learner_folder_lists_its_members_in_number_order(tmp_path):
    from sdagger_cli.learning.checkpoint import learner_members

    for k in range(12):
        (tmp_path / f"policy_{k}.pt").write_bytes(b"")
    (tmp_path / "eval_states.npz").write_bytes(b"")
    assert [p.name for p in learner_members(tmp_path)] == [f"policy_{k}.pt" for k in range(12)]
    (tmp_path / "policy_3.pt").unlink()
    (tmp_path / "policy_3.pt").mkdir()
    with pytest.raises(UserInputError, match="unexpected folder 'policy_3.pt'"):
        learner_members(tmp_path)


def test_write_states_helper_keeps_the_row_consistent(valid, tmp_path):
    """The fixture's own helper: states rewritten with their row's eval_unsafe_share."""
    root = tmp_path / "tree"
    shutil.copytree(valid, root)
    run = RunDir.of(root, "selective", 0)
    n = records.run_facts(yaml.safe_load(run.config.read_text()), "config").eval_samples
    write_states(run, 1, np.zeros(n), np.zeros(n), np.arange(n) % 4 == 0)
    assert records.read_iterations(run.iterations)[1].eval_unsafe_share == 0.25
    assert write_report(root, progress=False, tables_only=True).complete  # read_run checks states


def _evaluation():
    """A closed-loop evaluation as learning.evaluate returns it, its figures made up."""
    from sdagger_cli.learning.figures import ClosedLoopEvaluation, DetectorFigures

    return ClosedLoopEvaluation(
        track="train", samples=100, cars=4, mean_l2=0.3, l2_steering=0.1, l2_speed=0.2,
        unsafe_share=0.1, per_class={}, detector=DetectorFigures(0.5, 0.5, 0.5, 0.1),
        mean_abs_steering_error_deg=1.0, mean_abs_speed_error_ms=0.5, mean_speed_ms=10.0,
        offroad_events=0, offroad_per_km=0.0, mean_abs_lateral_m=0.1, distance_m=100.0,
        longest_stretch_m=100.0, full_laps=0, clean_laps=0, full_lap_share=None, wall_s=0.1)


def _row_with_takeovers(takeovers: dict[str, int], evaluation=None) -> IterationRow:
    from sdagger_cli.algorithms.types import CollectStats
    from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES

    per_class = {name: {"weakness": 0.1, "mean_l2": 0.2} for name in CLASS_NAMES}
    assert set(UNSAFE_CLASS_NAMES) <= set(per_class)
    validation = {"per_class": per_class, "mean_l2": 0.2, "unsafe_share": 0.1}
    stats = CollectStats(queries=320, takeovers_by_rule=dict(takeovers))
    evaluation = _evaluation() if evaluation is None else evaluation
    return IterationRow.build(1, stats, {}, validation, evaluation, 3120, 1.0)


def test_a_rows_evaluation_is_typed_never_a_plain_dict():
    """The row takes pi_i's closed-loop evaluation as learning.evaluate returns it, a
    ClosedLoopEvaluation read by attribute; a dict of the same figures is refused."""
    row = _row_with_takeovers({})
    assert (row.eval_mean_l2, row.detector_auroc, row.eval_distance_m) == (0.3, 0.5, 100.0)
    as_dict = _evaluation().to_dict()
    with pytest.raises(TypeError, match="ClosedLoopEvaluation, not dict"):
        _row_with_takeovers({}, as_dict)


@pytest.mark.parametrize("algo", available())
def test_every_take_over_rule_of_every_algorithm_reaches_its_column(algo):
    """Each rule an algorithm declares (Algorithm.rules) is counted in iterations.csv's
    takeovers_<rule> (LazyDAgger's classifier among them); a rule without a fixed column gets
    one of its own, namespaced, and is never dropped."""
    from sdagger_cli.algorithms import get_algorithm

    rules = get_algorithm(algo).rules
    counts = {rule: 7 + k for k, rule in enumerate(rules)}
    flat = _row_with_takeovers(counts).flat()
    assert {rule: flat[f"takeovers_{rule}"] for rule in rules} == counts
    others = [c for c in flat if c.startswith("takeovers_") and c[10:] not in rules]
    assert all(flat[c] is None for c in others)
    assert _row_with_takeovers({"undeclared": 1}).flat()["takeovers_undeclared"] == 1


def test_a_new_algorithms_rule_and_plan_key_reach_iterations_csv_and_the_report(tmp_path):
    """An algorithm registered outside the package, with a take-over rule and a Plan.log key
    no fixed column has, runs: both are columns of its iterations.csv (takeovers_coin,
    plan_coin_share), read back by the schema, and rows of the report's gates table; a
    corrupt value in one is one line naming the file and the column."""
    from dataclasses import dataclass

    import sdagger_cli.algorithms as algorithms
    from sdagger_cli.algorithms import register
    from sdagger_cli.algorithms.dagger import Dagger
    from sdagger_cli.algorithms.types import Decision, Plan
    from sdagger_cli.config.load import load_config
    from sdagger_cli.runs.loop import Run

    @dataclass(frozen=True)
    class CoinPlan(Plan):
        share: float

        def log(self) -> dict:
            return {"coin_share": self.share, "coin_label": "heads"}

    class Coin(Dagger):
        rules = ("coin",)

        def begin_iteration(self, iteration, validation, solo_drive=None, generator=None):
            return CoinPlan(0.25)

        def decide(self, step, plan):
            if step.rng.random() < plan.share:
                return Decision(expert_drives=True, query=True, hand_back=True, rule="coin")
            return Decision(expert_drives=False, query=True)

    try:
        register("test_coin", title="Coin")(Coin)
        Run(load_config(["experiment=smoke"], algo="test_coin"), 0,
            tmp_path / "smoke").execute(progress=False)
        run = RunDir.of(tmp_path / "smoke", "test_coin", 0)
        header = run.iterations.read_text().splitlines()[0].split(",")
        assert header[-3:] == ["plan_coin_label", "plan_coin_share", "takeovers_coin"]
        rows = records.read_iterations(run.iterations)
        assert [r.extra for r in rows[1:]] == [
            {"plan_coin_label": "heads", "plan_coin_share": 0.25,
             "takeovers_coin": r.extra["takeovers_coin"]} for r in rows[1:]]
        assert all(0 < r.extra["takeovers_coin"] <= r.queries for r in rows[1:])
        assert rows[0].extra == {}
        result = write_report(tmp_path / "smoke", progress=False, tables_only=True)
        gates = (tmp_path / "smoke" / "report" / "gates_table.csv").read_text()
        assert "test_coin,takeovers_coin," in gates and "test_coin,plan_coin_share,0.250" in gates
        assert "gates_table" in " ".join(str(p) for p in result.written)
        text = run.iterations.read_text()
        run.iterations.write_text(text.replace(",0.25,", ",inf,", 1))
        with pytest.raises(UserInputError, match="column 'plan_coin_share' is not a finite"):
            records.read_iterations(run.iterations)
    finally:
        algorithms._REGISTRY.pop("test_coin", None)


def test_summary_totals_are_the_rows_sums():
    """summary.json's totals come from rows 1..N alone (records.run.round_totals): here three
    rounds with known counts, the second capped, give the sums worked out by hand."""
    from sdagger_cli.runs.records.run import round_totals
    from test_report import make_row

    rng = np.random.default_rng(0)
    rows = [make_row("safedagger", i, rng, capped=(i == 2), dominant="", queries=10)
            for i in range(4)]
    for row, (queries, safe, calls, handovers) in zip(
            rows[1:], [(10, 4, 30, 2), (5, 5, 0, 1), (10, 0, 7, 0)], strict=True):
        row.queries, row.detector_labels = queries, 0
        row.queries_true = {**row.queries_true, "safe": safe}
        row.expert_calls, row.handovers = calls, handovers
    assert round_totals(rows) == {
        "queries_total": 25, "queries_per_iteration": [10, 5, 10], "budget_spent": False,
        "capped_iterations": [2], "query_unsafe_share": (6 + 0 + 10) / 25,
        "expert_calls_total": 37, "handovers_total": 3}
