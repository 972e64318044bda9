"""`sdagger report` on a fixture results tree: files, contents, CI, determinism, bad input."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from sdagger_cli import paper_values
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES, UNSAFE_CLASS_NAMES
from sdagger_cli.report import mean_ci, t_ppf, write_report

ALGOS = ("selective", "safedagger", "dagger", "ensembledagger", "bc")
SEEDS = (0, 1)
ITERATIONS = 3
QUERIES = 32
TRACKS = ("test1", "test2", "test3")
COLUMNS = (
    ["iteration", "queries", *(f"queries_{c}" for c in CLASS_NAMES)]
    + [f"weakness_{c}" for c in UNSAFE_CLASS_NAMES]
    + [f"val_l2_{c}" for c in CLASS_NAMES]
    + ["val_mean_l2", "eval_mean_l2", "eval_offroad_per_km", "eval_mean_abs_lateral_m",
       "eval_distance_m", "expert_calls", "handovers", "wall_s", "dominant", "allowable"]
)
TABLES = ("query_table", "weakness_table", "test_tracks_table", "summary_table")
FIGURES = ("per_class_l2", "convergence", "queries_per_class")


def write_run(root: Path, algo: str, seed: int, rng: np.random.Generator) -> dict:
    """One plausible run directory; returns what the tests check against."""
    run = root / algo / f"seed_{seed}"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"algo: {algo}\nseed: {seed}\n")
    iterations = [ITERATIONS] if algo == "bc" else list(range(ITERATIONS + 1))
    rows = []
    for iteration in iterations:
        interactive = algo != "bc" and iteration > 0
        counts = rng.multinomial(QUERIES, [0.0, 0.1, 0.3, 0.1, 0.4, 0.05, 0.05]) if interactive \
            else np.zeros(7, dtype=int)
        weakness = np.round(rng.uniform(0, 1, 6), 3)
        val_l2 = np.round(rng.uniform(0.2, 2.0, 7), 4)
        val_l2[3] = np.nan if iteration == 1 else val_l2[3]
        top = [UNSAFE_CLASS_NAMES[i] for i in sorted(np.argsort(-weakness)[:2])]
        row = {
            "iteration": iteration, "queries": int(counts.sum()),
            **{f"queries_{c}": int(n) for c, n in zip(CLASS_NAMES, counts, strict=True)},
            **{f"weakness_{c}": w for c, w in zip(UNSAFE_CLASS_NAMES, weakness, strict=True)},
            **{f"val_l2_{c}": v for c, v in zip(CLASS_NAMES, val_l2, strict=True)},
            "val_mean_l2": round(float(np.nanmean(val_l2)), 4),
            "eval_mean_l2": round(1.5 / (1 + iteration) + rng.uniform(0, 0.1), 4),
            "eval_offroad_per_km": round(rng.uniform(0, 2), 3),
            "eval_mean_abs_lateral_m": round(rng.uniform(0, 1), 3),
            "eval_distance_m": 1000.0, "expert_calls": int(rng.integers(0, 100)),
            "handovers": int(rng.integers(0, 20)), "wall_s": round(rng.uniform(1, 5), 2),
            "dominant": ";".join(top) if algo == "selective" else "",
            "allowable": "LS;HS" if algo == "selective" else "",
        }
        rows.append(row)
    with (run / "iterations.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    summary = {
        "algo": algo, "seed": seed, "queries_total": sum(r["queries"] for r in rows),
        "queries_per_iteration": [r["queries"] for r in rows],
        "test_mean_l2": {t: round(rng.uniform(0.3, 0.6), 4) for t in TRACKS},
        "best_iteration": iterations[-1], "wall_s": 12.5, "extra_key": [1, 2],
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "DONE").write_text("")
    return {"rows": rows, "summary": summary}


def make_tree(root: Path) -> dict:
    rng = np.random.default_rng(0)
    return {(a, s): write_run(root, a, s, rng) for a in ALGOS for s in SEEDS}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("results") / "smoke"
    truth = make_tree(root)
    return root, truth, write_report(root, progress=False)


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_every_table_and_figure_is_written(report):
    root, _, result = report
    expected = [root / "report" / f"{t}{s}" for t in TABLES for s in (".md", ".csv", ".tex")]
    expected += [root / "report" / f"{f}{s}" for f in FIGURES for s in (".png", ".pdf")]
    for path in expected:
        assert path.is_file() and path.stat().st_size > 0, path
    assert set(expected) <= set(result.written)
    assert (root / "report" / "index.md").is_file()
    assert result.missing == [] and result.skipped == [] and result.complete
    assert list(result.runs) == ["selective", "safedagger", "ensembledagger", "dagger", "bc"]
    assert not list((root / "report").glob(".*")), "temporary files left behind"
    assert (root / "report" / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (root / "report" / "per_class_l2.pdf").read_bytes()[:5] == b"%PDF-"


def test_query_table_totals_and_paper_values(report):
    root, truth, _ = report
    rows = {row["iteration"]: row for row in read_csv(root / "report" / "query_table.csv")}
    for name in UNSAFE_CLASS_NAMES:
        total = np.mean([sum(r[f"queries_{name}"] for r in truth["selective", s]["rows"])
                         for s in SEEDS])
        assert float(rows["total"][f"selective_{name}"]) == pytest.approx(total)
    assert float(rows["total"]["selective_all"]) == QUERIES * ITERATIONS
    assert float(rows["total"]["safedagger"]) == QUERIES * ITERATIONS
    first = np.mean([truth["selective", s]["rows"][1]["queries_HR"] for s in SEEDS])
    assert float(rows["1"]["selective_HR"]) == pytest.approx(first)
    assert rows["total"]["paper_selective_all"] == "3200"
    assert rows["total"]["paper_safedagger"] == "3200"
    assert rows["1"]["paper_selective_HL"] == "127" and rows["10"]["paper_selective_HL"] == "205"
    assert rows["4"]["selective_HL"] == ""  # our runs stop at 3, the paper's go on to 10
    markdown = (root / "report" / "query_table.md").read_text()
    assert "| Total |" in markdown and "3200" in markdown
    tex = (root / "report" / "query_table.tex").read_text()
    assert "\\hline\\hline" in tex and "\\begin{tabular}" in tex and "3200" in tex


def test_weakness_table_marks_dominant_classes(report):
    root, truth, _ = report
    rows = read_csv(root / "report" / "weakness_table.csv")
    first = rows[0]
    assert first["iteration"] == "1" and first["policy_iteration"] == "0"
    mean_ll = np.mean([truth["selective", s]["rows"][0]["weakness_LL"] for s in SEEDS])
    assert first["LL"] == f"{mean_ll:.3f}"
    assert first["paper_HL"] == "0.321" and first["paper_dominant"] == "HL;HR"
    assert len(first["dominant"].split(";")) == 2
    markdown = (root / "report" / "weakness_table.md").read_text().splitlines()
    paper_row = next(line for line in markdown if line.startswith("| 1 |"))
    assert "**0.321**" in paper_row and "**0.694**" in paper_row and "**0.004**" not in paper_row
    ours_bold = [line.count("**") // 2 for line in markdown if line.startswith("| ")][1:]
    assert ours_bold[: ITERATIONS + 1] == [4] * (ITERATIONS + 1)  # two ours, two paper's
    assert "\\textbf{0.321}" in (root / "report" / "weakness_table.tex").read_text()


def test_test_tracks_table_has_ci_and_paper_values(report):
    root, truth, _ = report
    markdown = (root / "report" / "test_tracks_table.md").read_text()
    assert "0.4794" in markdown and "0.5518" in markdown and "0.3254" in markdown
    rows = {row["track"]: row for row in read_csv(root / "report" / "test_tracks_table.csv")}
    values = [truth["selective", s]["summary"]["test_mean_l2"]["test1"] for s in SEEDS]
    half = 12.706204736 * np.std(values, ddof=1) / math.sqrt(2)
    assert rows["test1"]["selective_mean"] == f"{np.mean(values):.4f}"
    assert rows["test1"]["selective_ci95"] == f"{half:.4f}"
    assert rows["test1"]["selective_n"] == "2"
    assert rows["test1"]["paper_selective"] == "0.4794"
    assert f"{np.mean(values):.4f} ± {half:.4f}" in markdown
    assert "$\\pm$" in (root / "report" / "test_tracks_table.tex").read_text()
    summary = {row["algo"]: row for row in read_csv(root / "report" / "summary_table.csv")}
    assert summary["bc"]["queries_total"] == "0"
    assert summary["dagger"]["queries_total"] == str(QUERIES * ITERATIONS)


def test_mean_ci_on_a_hand_made_example():
    assert t_ppf(0.975, 1) == pytest.approx(12.706204736, rel=1e-9)
    assert t_ppf(0.975, 4) == pytest.approx(2.776445105, rel=1e-9)
    assert t_ppf(0.975, 29) == pytest.approx(2.045229642, rel=1e-9)
    mean, half, n = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0, float("nan")])
    assert (mean, n) == (3.0, 5)
    assert half == pytest.approx(2.776445105 * math.sqrt(2.5) / math.sqrt(5), rel=1e-9)
    mean, half, n = mean_ci([0.7])
    assert mean == 0.7 and math.isnan(half) and n == 1
    assert math.isnan(mean_ci([])[0])


def test_rerun_gives_byte_identical_tables(report, tmp_path):
    root, _, _ = report
    copy = tmp_path / "elsewhere"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("report"))
    write_report(copy, progress=False)
    write_report(copy, progress=False)
    for name in TABLES:
        for suffix in (".md", ".csv", ".tex"):
            first = (root / "report" / f"{name}{suffix}").read_bytes()
            assert first == (copy / "report" / f"{name}{suffix}").read_bytes(), name + suffix
    assert (root / "report/index.md").read_bytes() == (copy / "report/index.md").read_bytes()


def test_partial_results_report_the_rest_and_name_what_is_missing(tmp_path):
    root = tmp_path / "partial"
    make_tree(root)
    (root / "dagger" / "seed_1" / "DONE").unlink()
    (root / "bc" / "seed_0" / "summary.json").unlink()
    shutil.rmtree(root / "ensembledagger" / "seed_1")
    (root / "_cache").mkdir()
    result = write_report(root, progress=False)
    assert result.missing == [
        "dagger/seed_1 (no DONE: unfinished run)",
        "bc/seed_0 (no summary.json)",
        "ensembledagger/seed_1 (not run)",
    ]
    assert not result.complete and "dagger/seed_1" in result.missing_line()
    assert result.runs["dagger"] == [0] and result.runs["bc"] == [1]
    summary = {row["algo"]: row for row in read_csv(root / "report" / "summary_table.csv")}
    assert summary["dagger"]["seeds"] == "0" and summary["selective"]["seeds"] == "0;1"
    assert "dagger/seed_1 (no DONE" in (root / "report" / "index.md").read_text()


def test_tables_needing_an_absent_algorithm_are_skipped(tmp_path):
    root = tmp_path / "noselective"
    make_tree(root)
    write_report(root, progress=False)
    shutil.rmtree(root / "selective")
    result = write_report(root, progress=False)
    assert [item.split(" ")[0] for item in result.skipped] == [
        "query_table", "weakness_table", "per_class_l2"]
    assert result.missing == []
    assert not (root / "report" / "query_table.md").exists(), "stale table left behind"
    assert (root / "report" / "test_tracks_table.md").is_file()
    assert "Selective SafeDAgger" not in read_csv(root / "report" / "summary_table.csv")[0]


def test_missing_or_empty_results_dir_is_a_user_error(tmp_path):
    with pytest.raises(UserInputError, match="does not exist"):
        write_report(tmp_path / "nowhere", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserInputError, match="no runs"):
        write_report(tmp_path / "empty", progress=False)
    run = tmp_path / "unfinished" / "selective" / "seed_0"
    run.mkdir(parents=True)
    with pytest.raises(UserInputError, match="no complete runs"):
        write_report(tmp_path / "unfinished", progress=False)


@pytest.mark.parametrize(
    ("name", "text", "fragment"),
    [
        ("iterations.csv", "iteration,queries\n0,0\n1,abc\n", "not a number"),
        ("iterations.csv", "iteration,eval_mean_l2\n0,0.5\n", "no column queries"),
        ("iterations.csv", "iteration,queries\n0,0\n0,5\n", "appears twice"),
        ("iterations.csv", "iteration,queries\n0,0,7\n", "wrong number of fields"),
        ("iterations.csv", "", "empty CSV"),
        ("summary.json", "{not json", "not valid JSON"),
        ("summary.json", '{"test_mean_l2": [1, 2]}', "test_mean_l2"),
    ],
)
def test_corrupt_files_are_user_errors_naming_the_file(tmp_path, name, text, fragment):
    root = tmp_path / "corrupt"
    make_tree(root)
    bad = root / "safedagger" / "seed_1" / name
    bad.write_text(text)
    with pytest.raises(UserInputError, match=fragment) as caught:
        write_report(root, progress=False)
    assert str(bad) in str(caught.value)
    assert "\n" not in str(caught.value)
    assert not (root / "report").exists()


def test_paper_values_match_the_published_tables():
    assert paper_values.QUERY_SELECTIVE[1] == {
        "LL": 0, "HL": 127, "LR": 38, "HR": 155, "LS": 0, "HS": 0}
    assert sum(sum(row.values()) for row in paper_values.QUERY_SELECTIVE.values()) == 3207
    assert sum(paper_values.QUERY_SAFEDAGGER.values()) == paper_values.QUERY_TOTAL_SAFEDAGGER
    for iteration, row in paper_values.WEAKNESS.items():
        top = sorted(row, key=row.get, reverse=True)[:2]
        assert set(top) == set(paper_values.WEAKNESS_DOMINANT[iteration]), iteration
    assert paper_values.TEST_TRACKS["test1"] == {"selective": 0.4794, "safedagger": 0.5518}
