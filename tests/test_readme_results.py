"""The documents' results against the committed run records, so the two cannot drift apart:
each generated block (`sdagger report <folder> --doc <file>`: docs/results.md for the current
protocol, docs/archive/*.md for the superseded ones, the README's verdicts and headline blocks)
is what the report computes from its study's committed records now, every committed report the
documents cite is what `sdagger report` regenerates from them byte for byte, every number of
the archived version-1 page's typed seed-0 tables is version 1's seed-0 record, the README's
algorithm table is the registry's, and every document has a contents list and links that
resolve."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from sdagger_cli.algorithms import available, get_algorithm
from sdagger_cli.config.schema import PROTOCOL_VERSION
from sdagger_cli.report.build import FIGURES, TABLE_SUFFIXES, TABLES, write_report
from sdagger_cli.report.read import discover_runs
from sdagger_cli.report.readme import headline_block, readme_blocks, results_block
from sdagger_cli.report.selection import has_selections
from sdagger_cli.report.stress import stress_table
from sdagger_cli.report.verdicts import verdicts_block

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"
RESULTS_DOC = (DOCS / "results.md").read_text()
"""The current results: protocol 4's study, its variants and the controls."""
PROTOCOL_2_DOC = (DOCS / "archive" / "protocol-2.md").read_text()
"""Protocol 2's ten-seed study and its `calibrated` variant, archived, their blocks checked."""
ARCHIVE = DOCS / "archive" / "version-1.md"
ARCHIVE_DOC = ARCHIVE.read_text()
"""Version 1's study, archived, its blocks and typed tables still checked."""
CURRENT = ("results/v4/paper",)
"""The current protocol's study, whose results block docs/results.md holds."""
FINAL = ("results/paper", "results/calibrated/paper")
"""Protocol 2's ten-seed study and its variant: every algorithm on one grid of seeds."""
FINAL_VERSION = {"results/paper": 2, "results/calibrated/paper": 2}
"""The protocol version each of them was made under (docs/CHANGELOG.md)."""
V1 = ("results/v1/paper", "results/v1/calibrated/paper")
"""The version-1 study, kept as committed (moved from results/paper and results/calibrated)."""
STUDIES = (*CURRENT, *FINAL, *V1)
"""On disk, from the project root: every study with a results block."""
DOC_OF = {**dict.fromkeys(CURRENT, RESULTS_DOC), **dict.fromkeys(FINAL, PROTOCOL_2_DOC),
          **dict.fromkeys(V1, ARCHIVE_DOC)}
DOC_PATH = {id(RESULTS_DOC): "docs/results.md", id(PROTOCOL_2_DOC): "docs/archive/protocol-2.md",
            id(ARCHIVE_DOC): "docs/archive/version-1.md"}
MARKER_PREFIX = {**dict.fromkeys(CURRENT, "../"), **dict.fromkeys((*FINAL, *V1), "../../")}
"""How each study's document names it in its markers: from docs/, or from docs/archive/."""
HEADLINE = CURRENT[0]
"""The study the README's headline block is made from."""
RESULTS_HEADLINES = ("results/controls/paper_v2",)
"""The folders whose headline block docs/results.md holds (the ensemble controls)."""
CITED = ("results/controls/paper_v2", "results/v4/own_drive200/paper",
         "results/v3/paper")
"""Folders beyond STUDIES whose committed report tables the documents cite."""
FIVE = ("selective", "safedagger", "ensembledagger", "dagger", "bc")
EIGHT = (*FIVE, "hgdagger", "lazydagger", "thriftydagger")


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> Path:
    """A copy of exactly the committed files under results/ (a running study's runs beside
    them are not read); the folder itself where there is no git checkout."""
    try:
        listed = subprocess.run(["git", "ls-files", "-z", "results"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout.split("\0")
    except (OSError, subprocess.CalledProcessError):
        return ROOT
    copy = tmp_path_factory.mktemp("committed")
    for path in filter(None, listed):
        (copy / path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / path, copy / path)
    return copy


def readme_table(first_label: str, occurrence: int = 0) -> dict[str, list[str]]:
    """The archived version-1 page's pipe table holding a row that starts with
    ``first_label`` (its ``occurrence``-th such table): row label -> cells, bold marks
    removed."""
    lines = ARCHIVE_DOC.splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith(f"| {first_label} |")]
    i = starts[occurrence]
    while lines[i - 1].startswith("|"):
        i -= 1
    table = {}
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]
        table[cells[0]] = cells[1:]
    return table


@pytest.fixture(scope="module")
def study(committed):
    """Every committed run of version 1's paper protocol, by algorithm."""
    runs, missing = discover_runs(committed / V1[0])
    assert not missing, missing
    return runs


@pytest.fixture(scope="module")
def paper(study):
    """Seed 0 of every algorithm: what the typed tables quote."""
    assert all(runs[0].seed == 0 for runs in study.values())
    return {algo: runs[:1] for algo, runs in study.items()}


def test_the_version_1_records_hold_all_eight_algorithms(study):
    assert list(study) == list(EIGHT)  # the registry's order
    seeds = {algo: [run.seed for run in runs] for algo, runs in study.items()}
    assert all(seeds[a] == seeds["selective"] for a in FIVE)  # the study's five: one grid
    assert seeds["selective"] == list(range(len(seeds["selective"])))  # seeds 0..n-1
    assert all(seeds[a] == [0] for a in EIGHT if a not in FIVE)


@pytest.mark.parametrize("folder", FINAL)
def test_the_final_study_holds_every_algorithm_on_one_grid_of_seeds(committed, folder):
    """Seed by seed (`sdagger report --complete-seeds`): every committed seed has all its
    algorithms, seeds 0..n-1, one protocol version, the one it is declared to be made
    under."""
    runs, missing = discover_runs(committed / folder)
    assert not missing, missing
    algos = EIGHT if folder == "results/paper" else FIVE
    assert list(runs) == list(algos)
    seeds = {algo: [run.seed for run in algo_runs] for algo, algo_runs in runs.items()}
    assert all(seeds[a] == list(range(len(seeds[algos[0]]))) for a in algos), seeds
    versions = {yaml.safe_load(run.run_dir.config.read_text())["protocol_version"]
                for algo_runs in runs.values() for run in algo_runs}
    assert versions == {FINAL_VERSION[folder]}
    assert FINAL_VERSION[folder] <= PROTOCOL_VERSION


@pytest.mark.parametrize("folder", STUDIES)
def test_each_results_doc_block_is_what_report_computes_from_the_records(committed, folder):
    doc = DOC_OF[folder]
    blocks = readme_blocks(doc)
    assert set(blocks) == {f"{MARKER_PREFIX[s]}{s}" for s in STUDIES if DOC_OF[s] is doc}
    runs, missing = discover_runs(committed / folder)
    assert not missing, missing
    name = f"{MARKER_PREFIX[folder]}{folder}"
    assert blocks[name] == results_block(runs, name), (
        f"stale: run `sdagger report {folder} --tables-only --doc {DOC_PATH[id(doc)]}`")


@pytest.mark.parametrize("folder", RESULTS_HEADLINES)
def test_the_results_doc_headline_blocks_are_what_report_computes(committed, folder):
    """docs/results.md's small tables (the controls'), and none in the archive pages."""
    blocks = readme_blocks(RESULTS_DOC, "headline")
    assert set(blocks) == {f"../{f}" for f in RESULTS_HEADLINES}
    assert readme_blocks(PROTOCOL_2_DOC, "headline") == readme_blocks(ARCHIVE_DOC, "headline") == {}
    runs, missing = discover_runs(committed / folder)
    assert not missing, missing
    assert blocks[f"../{folder}"] == headline_block(runs, f"../{folder}"), (
        f"stale: run `sdagger report {folder} --tables-only --doc docs/results.md`")


RESULTS_LINES = 500
"""docs/results.md holds the current results only; the superseded ones are in docs/archive/."""
PAGES = ("results.md", "archive/protocol-2.md", "archive/protocol-3.md")
"""The result pages whose contents list names every ``##`` heading."""


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _headings(text: str, level: str = "##") -> list[str]:
    fence = False
    found = []
    for line in text.splitlines():
        fence ^= line.startswith("```")
        if not fence and line.startswith(level + " "):
            found.append(line[len(level) + 1:])
    return found


def test_the_results_page_is_short_and_opens_with_its_contents_and_how_to_read_it():
    lines = RESULTS_DOC.splitlines()
    assert len(lines) <= RESULTS_LINES, f"docs/results.md has {len(lines)} lines"
    headings = _headings(RESULTS_DOC)
    assert headings[:2] == ["Contents", "How to read the tables"]


@pytest.mark.parametrize("page", PAGES)
def test_each_results_page_lists_every_section(page):
    text = (DOCS / page).read_text()
    listed = set(re.findall(r"^- \[[^\]]*\]\(#([^)]+)\)", text, flags=re.M))
    wanted = {_anchor(h) for h in _headings(text) if h != "Contents"}
    assert wanted <= listed, sorted(wanted - listed)


def _markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md")), *sorted(DOCS.glob("archive/*.md"))]


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_of_the_documents_resolves(path):
    """Every link to a file of the repository names one that exists, and every #anchor into a
    Markdown page names one of its headings, so moving a section cannot leave a link behind."""
    text = path.read_text()
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        where = (path.parent / file).resolve() if file else path
        if not where.exists():
            broken.append(target)
        elif anchor and where.suffix == ".md":
            page = where.read_text()
            anchors = {_anchor(h) for level in ("#", "##", "###", "####")
                       for h in _headings(page, level)}
            anchors |= set(re.findall(r'<a id="([^"]+)"', page))
            if anchor not in anchors:
                broken.append(target)
    assert not broken, broken


README_LINES = 250
"""A short README: what it is, how to run it, the answer; the rest is in docs/."""


def test_the_readme_is_short_and_opens_with_how_to_run_it():
    lines = README.splitlines()
    assert len(lines) <= README_LINES, f"README.md has {len(lines)} lines, over {README_LINES}"
    first = "\n".join(lines[:25])
    assert "make demo" in first and "make test" in first
    assert "## Glossary" in README


def test_the_readme_headline_block_is_what_report_computes_from_the_records(committed):
    """The README keeps one small generated table, and no full results block."""
    assert readme_blocks(README) == {}
    blocks = readme_blocks(README, "headline")
    assert set(blocks) == {HEADLINE}
    runs, missing = discover_runs(committed / HEADLINE)
    assert not missing, missing
    assert blocks[HEADLINE] == headline_block(runs, HEADLINE), (
        f"stale: run `sdagger report {HEADLINE} --doc README.md`")


VERDICT_FOLDERS = ("results/v4/paper", "results/paper")
"""The regimes whose verdicts the README's first screen states: the paper's clean D0 (the
current protocol) and the noise-injected D0 (protocol 2's ten-seed study)."""


def test_the_readme_states_both_regimes_verdicts_from_the_records(committed):
    """Each regime's verdicts block is what report.verdicts makes from the committed records
    (which words every claims-table row in its place: tests/test_verdicts.py), and the two
    blocks are at most ten lines together."""
    import pandas as pd

    from test_verdicts import readings

    blocks = readme_blocks(README, "verdicts")
    assert list(blocks) == list(VERDICT_FOLDERS)
    assert sum(len(body.splitlines()) for body in blocks.values()) <= 10
    for folder, body in blocks.items():
        runs, missing = discover_runs(committed / folder)
        assert not missing, missing
        assert body == verdicts_block(runs, folder), (
            f"stale: run `sdagger report {folder} --doc README.md`")
        claims = pd.read_csv(committed / folder / "report" / "claims_table.csv", dtype=str)
        said = [verdict for line in body.splitlines() for verdict, _, _ in readings(line)]
        assert len(claims) >= 8 and sorted(said) == sorted(claims["verdict"])  # every claim


def test_the_readme_algorithm_table_is_the_registry():
    """Name, title and citation of every registered algorithm, in `sdagger algos` order."""
    lines = README.splitlines()
    start = lines.index("| name | title | citation | rule (the paper's protocol, in short) |")
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")][:3])
    assert rows == [[f"`{name}`", get_algorithm(name).title, get_algorithm(name).cite]
                    for name in available()]


@pytest.mark.parametrize("folder", STUDIES)
def test_the_committed_records_regenerate_the_committed_report(committed, folder, tmp_path):
    """`sdagger report --tables-only` on a fresh clone: every table is made from the records
    alone, none skipped (but the beyond-paper table of a study of the paper's five), and
    byte-identical to the committed one; every committed figure is present. The figures are
    not drawn here (test_report.py draws each from constructed records, the smoke grid's
    report from real ones, and each study's publishing from these at every seed)."""
    fresh = tmp_path / "fresh"
    shutil.copytree(committed / folder, fresh, ignore=shutil.ignore_patterns("report"))
    result = write_report(fresh, progress=False, tables_only=True)
    assert result.complete, result.missing
    five_only = set(result.runs) == set(FIVE)
    # the five have no gate columns; records made before protocol 3 have no selections
    skipped = [t for t in TABLES if (five_only and t in ("beyond_table", "gates_table"))
               or (t == "selection_table" and not has_selections(result.reported))]
    assert [item.split(" ")[0] for item in result.skipped] == skipped
    assert result.not_redrawn == list(FIGURES)
    assert not (committed / folder / "report" / "beyond_table.md").exists() or not five_only
    for name in (t for t in TABLES if t not in skipped):
        for suffix in TABLE_SUFFIXES:
            made = (fresh / "report" / name).with_suffix(suffix).read_bytes()
            kept = (committed / folder / "report" / name).with_suffix(suffix).read_bytes()
            assert made == kept, f"{folder}/report/{name}{suffix} is stale"
    for name in FIGURES:  # the PNGs are committed (the PDFs are not)
        assert (committed / folder / "report" / name).with_suffix(".png").is_file(), name


@pytest.mark.parametrize("folder", CITED)
def test_every_cited_report_regenerates_from_its_records(committed, folder, tmp_path):
    """The report tables the documents quote (repair, selection, claims, ...) of the folders
    beyond the studies above: `sdagger report --tables-only` on the committed records writes
    every committed table byte for byte, and no other."""
    fresh = tmp_path / "fresh"
    shutil.copytree(committed / folder, fresh, ignore=shutil.ignore_patterns("report"))
    result = write_report(fresh, progress=False, tables_only=True)
    assert result.complete, result.missing
    for name in TABLES:
        for suffix in TABLE_SUFFIXES:
            made = (fresh / "report" / name).with_suffix(suffix)
            kept = (committed / folder / "report" / name).with_suffix(suffix)
            assert made.exists() == kept.exists(), f"{kept}"
            if kept.exists():
                stale = f"{folder}/report/{name}{suffix} is stale"
                assert made.read_bytes() == kept.read_bytes(), stale


@pytest.mark.parametrize("label, algos, occurrence", [
    ("test1", EIGHT, 0),          # the eight-algorithm table
    ("test1 mean l2", FIVE, 0),   # the paper protocol's table
])
def test_readme_test_track_l2_is_the_records(paper, label, algos, occurrence):
    table = readme_table(label, occurrence)
    for track in ("test1", "test2", "test3"):
        row = table[track if label == "test1" else f"{track} mean l2"]
        expected = [f"{paper[a][0].summary['test_mean_l2'][track]:.3f}" for a in algos]
        assert row[:len(algos)] == expected, track


def test_readme_queries_row_is_the_records(paper):
    row = readme_table("test1", 0)["queries"]
    assert row == [f"{paper[a][0].summary['queries_total']:g}" for a in EIGHT]


def test_readme_calibrated_table_is_its_records(committed):
    runs, missing = discover_runs(committed / V1[1])
    assert not missing, missing
    table = readme_table("test1 mean l2", 1)
    for track in ("test1", "test2", "test3"):
        assert all(runs[a][0].seed == 0 for a in FIVE)
        expected = [f"{runs[a][0].summary['test_mean_l2'][track]:.3f}" for a in FIVE]
        assert table[f"{track} mean l2"] == expected, track


def test_readme_stress_table_is_the_reports(paper):
    """Off-road events per km per stress track, and over all five, as the report's own
    stress_table prints them (its rounding)."""
    shown = stress_table(paper).shown
    report = {}
    track = ""
    for cells in shown.itertuples(index=False):
        track = cells[0] or track
        report[track, cells[1]] = [c.replace("**", "") for c in cells[2:]]
    names = {"stress_tight (10 m radii)": "stress_tight",
             "stress_narrow (4.5 m road)": "stress_narrow", "stress_chicane": "stress_chicane",
             "stress_clockwise": "stress_clockwise", "stress_mix": "stress_mix",
             "all five, mean": "all"}
    table = readme_table("stress_tight (10 m radii)")
    titles = list(dict.fromkeys(algo for _, algo in report))
    assert len(titles) == len(EIGHT)
    for label, track in names.items():
        assert table[label] == [report[track, t][1] for t in titles], label  # off-road / km
    assert table["all five, mean l2"] == [report["all", t][0] for t in titles]



COMMITTED_STUDIES = ("regime_v4",)
"""The studies of studies/ whose runs, table and figure are committed under results/."""


@pytest.mark.parametrize("name", COMMITTED_STUDIES)
def test_the_committed_study_regenerates_its_table_from_its_spec(committed, name, monkeypatch,
                                                                 capsys):
    """`sdagger study studies/<name>.yaml --results results` in a fresh clone: every job is
    finished, so nothing runs, and the table it writes is byte-identical to the committed
    one, beside a freshly drawn figure."""
    from conftest import call_main
    from sdagger_cli.tools.study import plan

    shutil.copytree(ROOT / "studies", committed / "studies", dirs_exist_ok=True)
    monkeypatch.chdir(committed)
    spec, table = Path(f"studies/{name}.yaml"), Path("results") / name / "study.md"
    jobs = plan(spec, Path("results")).jobs
    assert all(job.run.finished for job in jobs), [job.run.path for job in jobs]
    kept = table.read_bytes()
    (table.parent / "study.png").unlink()
    code, out, err = call_main(monkeypatch, capsys, "study", str(spec), "--results", "results")
    assert code == 0, err
    assert f"skipped {len(jobs)} finished job(s)" in out  # nothing ran
    assert table.read_bytes() == kept, f"results/{name}/study.md is stale"
    assert (table.parent / "study.png").is_file()


SESSION_WORDS = re.compile(
    r"\b(this|last|next|earlier|previous) session\b|(?<![/`])\btoday\b(?![/_=`])", re.IGNORECASE)
"""Words that date a document to the day it was written; the records' own setting names
(`today`, `results/regime/today*`, protocol 2's noise-injected D0) are names, not dates."""


def _tracked(*patterns: str) -> list[Path]:
    try:
        listed = subprocess.run(["git", "ls-files", "-z", *patterns], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout.split("\0")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("no git checkout")
    return [ROOT / p for p in listed if p and not p.startswith("results/")]


def test_no_file_names_an_issue_of_the_tracker():
    """The tracker is not part of the repository: no "issue N" in its text, CHANGELOG too."""
    named = [f"{p.relative_to(ROOT)}:{i}" for p in _tracked("*.md", "*.py", "*.yaml")
             for i, line in enumerate(p.read_text().splitlines(), 1)
             if re.search(r"issue #?[0-9]", line, re.IGNORECASE)]
    assert not named, named


def test_the_documents_name_no_commit_and_no_session_but_in_the_changelog():
    """A document states what holds now: the commits a figure was measured at are in
    docs/CHANGELOG.md (Measurements), and no page says "this session" or "today"."""
    pages = [p for p in _tracked("*.md") if p.name != "CHANGELOG.md"]
    tokens = {(p, t) for p in pages for t in re.findall(r"\b[0-9a-f]{7,40}\b", p.read_text())
              if re.search("[a-f]", t)}
    found = subprocess.run(["git", "cat-file", "--batch-check"], cwd=ROOT, check=True, text=True,
                           capture_output=True,
                           input="".join(f"{t}\n" for _, t in tokens)).stdout.splitlines()
    commits = {line.split()[0] for line in found if line.split()[1:2] == ["commit"]}
    hashes = sorted(f"{p.relative_to(ROOT)}: {t}" for p, t in tokens
                    if any(c.startswith(t) for c in commits))
    assert not hashes, hashes
    dated = [f"{p.relative_to(ROOT)}:{i}" for p in pages
             for i, line in enumerate(p.read_text().splitlines(), 1) if SESSION_WORDS.search(line)]
    assert not dated, dated
