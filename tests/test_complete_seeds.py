"""`sdagger report FOLDER --complete-seeds`: a study published seed by seed while later seeds
run. The report of the seeds every algorithm finished equals, byte for byte, the report of a
folder that holds only those seeds; the rest are named, and without the option they are
missing (exit 2)."""

from __future__ import annotations

import shutil

import numpy as np

from conftest import call_main
from sdagger_cli.report.readme import begin_marker, end_marker
from sdagger_cli.runs.rundir import RunDir
from test_report import write_run

TABLES = ("summary_table.md", "claims_table.md", "paired_table.md", "index.md")


def tree(root, seeds_of: dict[str, tuple[int, ...]]):
    rng = np.random.default_rng(11)
    for algo, seeds in seeds_of.items():
        for seed in seeds:
            write_run(root, algo, seed, rng)
    return root


def test_only_the_seeds_every_algorithm_finished_are_reported(tmp_path, monkeypatch, capsys):
    study = tree(tmp_path / "study", {"selective": (0, 1, 2), "safedagger": (0, 1, 2),
                                      "bc": (0, 1, 2)})
    (RunDir.of(study, "selective", 2).done).unlink()  # still running
    shutil.rmtree(RunDir.of(study, "bc", 1).path)  # not started yet
    reference = tmp_path / "reference"
    shutil.copytree(study, reference)
    for algo in ("selective", "safedagger", "bc"):
        for seed in (1, 2):
            shutil.rmtree(RunDir.of(reference, algo, seed).path, ignore_errors=True)

    code, out, err = call_main(monkeypatch, capsys, "report", str(study), "--tables-only")
    assert code == 2 and "selective/seed_2" in err  # unfinished: missing without the option
    shutil.rmtree(study / "report")
    doc = tmp_path / "doc.md"
    doc.write_text(f"{begin_marker('study')}\n{end_marker('study')}\n")
    code, out, err = call_main(monkeypatch, capsys, "report", str(study), "--tables-only",
                               "--complete-seeds", "--doc", str(doc))
    assert code == 0, err
    left_out = next(line for line in out.splitlines() if line.startswith("left out"))
    for name in ("selective/seed_1", "safedagger/seed_1", "selective/seed_2",
                 "safedagger/seed_2", "bc/seed_2"):
        assert name in left_out, left_out
    assert "not run" not in out  # bc's seed 1 is not "not run": its seed is left out
    reference_doc = tmp_path / "reference.md"
    reference_doc.write_text(f"{begin_marker('reference')}\n{end_marker('reference')}\n")
    code, _, err = call_main(monkeypatch, capsys, "report", str(reference), "--tables-only",
                             "--doc", str(reference_doc))
    assert code == 0, err
    block = doc.read_text().replace("study", "<root>")  # the block: the seeds kept, and only
    assert block == reference_doc.read_text().replace("reference", "<root>")  # those
    assert "seed" in block and block.count("\n") > 2  # a block was written, not left empty
    for name in TABLES:
        made = (study / "report" / name).read_text().replace(str(study), "<root>")
        kept = (reference / "report" / name).read_text().replace(str(reference), "<root>")
        assert made == kept, name


def test_no_complete_seed_is_one_line(tmp_path, monkeypatch, capsys):
    study = tree(tmp_path / "study", {"selective": (0,), "bc": (1,)})
    code, out, err = call_main(monkeypatch, capsys, "report", str(study), "--complete-seeds")
    assert code == 2 and err.count("\n") == 1 and "no seed" in err and "bc" in err, err
    assert not (study / "report").exists()
