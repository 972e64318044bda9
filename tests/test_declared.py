"""A report that cannot mislead: a comparison whose runs forfeited their budget or are the same
run reads "untestable"; a pre-registered claim is read on its one declared metric, and at
fewer seeds than declared it is "interim", never "supported"; every claims table prints the
interval its verdict reads, and a "supported" one excludes zero on the claimed side, in the
committed reports too; a study writes its declaration before any run and never changes it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import call_main
from sdagger_cli.errors import UserInputError
from sdagger_cli.report.claims import claims_table
from sdagger_cli.report.declared import held_to
from sdagger_cli.report.read import Run
from sdagger_cli.report.readings import Reading
from sdagger_cli.report.testable import budget_share, untestable
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.records.preregistration import PREREGISTRATION, parse_preregistration
from sdagger_cli.runs.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
T, N = 320, 10
CONFIG = {"loop": {"iterations": N, "queries_per_iteration": T}}


def run(folder: Path, algo: str, seed: int, queries: int = T, l2: float = 1.0,
        eval_l2: float = 1.0) -> Run:
    rows = [IterationRow(iteration=i, queries=queries if i else 0, eval_mean_l2=eval_l2 + i)
            for i in range(N + 1)]
    tests = {"test1": {"mean_l2": l2, "offroad_per_km": 1.0}}
    summary = {"test_mean_l2": {"test1": l2}, "test": tests,
               "selections": {rule: {"iteration": N, "test": tests, "test_mean_l2": {"test1": l2}}
                              for rule in ("validation", "closed_loop", "last")}}
    return Run(RunDir.of(folder, algo, seed), rows, summary, CONFIG)


def test_a_gate_that_forfeits_its_budget_is_untestable(tmp_path):
    spent = [run(tmp_path, "safedagger", s, queries=T, l2=1.0 + s) for s in range(4)]
    forfeited = [run(tmp_path, "selective", s, queries=T // 20, l2=0.9 + s) for s in range(4)]
    assert budget_share(spent) == 1.0 and budget_share(forfeited) == pytest.approx(0.05)
    words = untestable(("selective", forfeited), ("safedagger", spent))
    assert words == "untestable: Selective SafeDAgger spent 5% of its budget"
    assert untestable(("safedagger", spent), ("safedagger", spent[::-1][:0])) is None


def test_identical_runs_are_untestable_and_different_ones_are_not(tmp_path):
    ours = [run(tmp_path, "selective", s, l2=1.0 + s) for s in range(3)]
    theirs = [run(tmp_path, "safedagger", s, l2=1.0 + s + (s == 2)) for s in range(3)]
    assert untestable(("selective", ours), ("safedagger", theirs)) == (
        "untestable: identical row for row at seeds 0-1")
    moved = [run(tmp_path, "safedagger", s, l2=1.0 + s, eval_l2=1.01) for s in range(3)]
    assert untestable(("selective", ours), ("safedagger", moved)) is None


def test_the_claims_table_reads_untestable_where_the_gates_forfeited(tmp_path):
    runs = {"selective": [run(tmp_path, "selective", s, queries=3, l2=2.0 + 0.1 * s)
                          for s in range(5)],
            "safedagger": [run(tmp_path, "safedagger", s, queries=30, l2=1.0 + 0.3 * s)
                           for s in range(5)]}
    data = claims_table(runs).data
    paper = data[data["claim"].str.contains("below SafeDAgger|all iterations")]
    assert len(paper) == 2 and all(v.startswith("untestable: ") for v in paper["verdict"])
    assert "1%" in paper["verdict"].iloc[0] and "9%" in paper["verdict"].iloc[0]


DECLARED = {"seeds": 10, "claims": [
    {"first": "selective", "second": "safedagger", "metric": "test_l2", "select": "validation",
     "side": "below", "words": "Selective below SafeDAgger"}]}


def declared_runs(folder: Path, seeds: int, gap: float) -> dict[str, list[Run]]:
    (folder / PREREGISTRATION).write_text(yaml.safe_dump(DECLARED))
    rng = np.random.default_rng(0)
    return {"selective": [run(folder, "selective", s, l2=1.0 - gap + 0.01 * rng.normal(),
                              eval_l2=0.5) for s in range(seeds)],
            "safedagger": [run(folder, "safedagger", s, l2=1.0 + 0.01 * rng.normal())
                           for s in range(seeds)]}


def test_a_declared_claim_is_interim_below_its_seeds_and_read_at_them(tmp_path):
    early = claims_table(declared_runs(tmp_path, 4, gap=0.5)).data
    row = early[early["claim"] == "Selective below SafeDAgger"].iloc[0]
    assert row["verdict"] == "interim at 4 of 10 seeds" and "pre-registered" in row["measure"]
    # every other row is secondary and held to the declaration too
    others = early[early["claim"] != "Selective below SafeDAgger"]
    assert all("(secondary)" in m for m in others["measure"])
    assert not any(v in ("supported", "not supported") for v in early["verdict"])
    full = claims_table(declared_runs(tmp_path, 10, gap=0.5)).data
    row = full[full["claim"] == "Selective below SafeDAgger"].iloc[0]
    assert row["verdict"] == "supported" and row["n"] == "10"
    assert float(row["mean"]) == pytest.approx(-0.5, abs=0.02)


def test_interim_never_overrides_untestable_or_a_missing_comparison():
    plan = parse_preregistration(DECLARED, "spec")
    for words in ("untestable: identical row for row at seeds 0-3", "no SafeDAgger runs"):
        assert held_to(Reading(words, math.nan, math.nan, 4), plan).verdict == words
    late = held_to(Reading("not supported", 1.0, 0.1, 9), plan)
    assert late.verdict == "interim at 9 of 10 seeds"


@pytest.mark.parametrize("broken, field", [
    ({"seeds": 1, "claims": DECLARED["claims"]}, "seeds"),
    ({"seeds": 10, "claims": []}, "claims"),
    ({"seeds": 10, "claims": [{**DECLARED["claims"][0], "metric": "speed"}]}, "metric"),
    ({"seeds": 10, "claims": [{**DECLARED["claims"][0], "side": "left"}]}, "side"),
    ({"seeds": 10, "claims": [{**DECLARED["claims"][0], "select": "best"}]}, "select"),
])
def test_a_bad_declaration_is_one_line_naming_the_field(broken, field):
    with pytest.raises(UserInputError, match=field) as error:
        parse_preregistration(broken, "spec.yaml: preregistered")
    assert "\n" not in str(error.value)


def claims_tables() -> list[Path]:
    return sorted((ROOT / "results").rglob("report/claims_table.csv"))


@pytest.mark.parametrize("path", claims_tables(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_committed_supported_claim_prints_an_interval_off_zero_on_its_side(path):
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    assert {"level", "claimed", "ci_half"} <= set(table.columns)
    for _, row in table.iterrows():
        if row["verdict"] not in ("supported", "not supported"):
            continue
        mean, half = float(row["mean"]), float(row["ci_half"])
        side = -1 if row["claimed"] == "below 0" else 1
        if row["verdict"] == "not supported":
            side = -side
        assert side * mean - half > 0, (row["claim"], mean, half, row["level"])


def test_the_study_declares_before_any_run_and_refuses_a_changed_declaration(
        monkeypatch, capsys, tmp_path):
    from sdagger_cli.runs.study import read_study_spec
    from sdagger_cli.tools.study import write_preregistration

    spec_path = tmp_path / "s.yaml"
    spec = {"name": "s", "algos": ["selective", "safedagger"], "seeds": 10,
            "overrides": ["experiment=smoke"], "settings": {"a": []}, "table": "none",
            "preregistered": DECLARED}
    spec_path.write_text(yaml.safe_dump(spec))
    folder = tmp_path / "r" / "s" / "a" / "smoke"
    written = write_preregistration(read_study_spec(spec_path), {"a": folder})
    assert written == [folder / PREREGISTRATION]
    assert parse_preregistration(yaml.safe_load(written[0].read_text()), "x") == \
        read_study_spec(spec_path).preregistered
    assert write_preregistration(read_study_spec(spec_path), {"a": folder}) == []  # the same
    spec["preregistered"] = {**DECLARED, "seeds": 12}
    spec["seeds"] = 12
    spec_path.write_text(yaml.safe_dump(spec))
    before = written[0].read_text()
    code, _, err = call_main(monkeypatch, capsys, "study", str(spec_path), "--results",
                             str(tmp_path / "r"))
    assert code == 2 and "declares other seeds or claims" in err and err.count("\n") == 1
    assert written[0].read_text() == before


def test_a_declaration_must_be_read_at_the_study_seeds_on_algorithms_it_runs(tmp_path):
    from sdagger_cli.runs.study import read_study_spec

    spec_path = tmp_path / "s.yaml"
    base = {"name": "s", "algos": ["selective", "safedagger"], "seeds": 10,
            "settings": {"a": []}, "table": "none"}
    spec_path.write_text(yaml.safe_dump({**base, "preregistered": {**DECLARED, "seeds": 5}}))
    with pytest.raises(UserInputError, match="preregistered.seeds"):
        read_study_spec(spec_path)
    claim = {**DECLARED["claims"][0], "second": "random"}
    spec_path.write_text(yaml.safe_dump({**base, "preregistered": {**DECLARED,
                                                                   "claims": [claim]}}))
    with pytest.raises(UserInputError, match="claims\\[0\\]"):
        read_study_spec(spec_path)


def test_the_committed_paper_threshold_claim_reads_untestable():
    """At protocol 4 under the paper's gate the two learners forfeit their budget and are the
    same run at some seeds: the paper's claim cannot be tested there, and says so."""
    table = pd.read_csv(ROOT / "results/v4/paper/report/claims_table.csv", dtype=str,
                        keep_default_na=False)
    paper = table[table["claim"].str.contains("SafeDAgger's|than SafeDAgger")]
    assert len(paper) == 4
    assert all(v.startswith("untestable: ") and "of their budget" in v
               for v in paper["verdict"])


def test_a_declared_row_names_the_share_of_labels_the_fill_supplied(tmp_path):
    """A budget-matched round's fill spends labels no gate chose (report.testable): where a
    side's fills supplied more than 5% of its labels the declared row says how much, for each
    side; below that it says nothing."""
    runs = declared_runs(tmp_path, 3, gap=0.1)
    for k, found in enumerate(runs["selective"]):
        for row in found.rows[1:]:
            row.extra["budget_filled"] = 96 if k else 32  # 30% and 10% of T
    data = claims_table(runs).data
    measure = data[data["claim"] == "Selective below SafeDAgger"].iloc[0]["measure"]
    assert measure.endswith("; the fill supplied 23% of Selective SafeDAgger's labels and 0% "
                            "of SafeDAgger's labels")  # (2 x 96 + 32) / (3 x 320) = 23%
    for found in runs["selective"]:
        for row in found.rows[1:]:
            row.extra["budget_filled"] = 16  # 5%: not named
    data = claims_table(runs).data
    measure = data[data["claim"] == "Selective below SafeDAgger"].iloc[0]["measure"]
    assert measure.endswith("(pre-registered primary)")
