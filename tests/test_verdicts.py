"""The README's verdicts block (report.verdicts): every claim of the claims table, grouped
and in words, its verdict and interval as the table has them; the heading names the regime
from the recorded config; and `sdagger report --doc` rewrites the block between its markers."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
import yaml

from conftest import call_main
from sdagger_cli.report.build import write_report
from sdagger_cli.report.claims import (
    ALL_ITERATIONS_CLAIM,
    PREMISE_CLAIM,
    STRESS_CLAIM,
    TURN_SHARE_CLAIM,
    WEAKNESS_CLAIM,
    ensemble_claim,
    track_claim,
)
from sdagger_cli.report.read import discover_runs
from sdagger_cli.report.readme import begin_marker, end_marker, readme_blocks
from sdagger_cli.report.verdicts import verdicts_block
from test_report import TRACKS, read_csv, write_run

ALGOS = ("selective", "safedagger", "ensembledagger", "dagger", "bc", "thriftydagger",
         "dagger_x5")
"""Every group's algorithms: the paper's pair, the premise's and the gates' beside the control."""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A constructed tree (test_report.write_run) of ALGOS at seeds 0-2, and its tables."""
    root = tmp_path_factory.mktemp("verdicts") / "smoke"
    rng = np.random.default_rng(5)
    for algo in ALGOS:
        for seed in range(3):
            write_run(root, algo, seed, rng)
    write_report(root, progress=False, tables_only=True)
    return root

GROUPS = {
    "- the paper's claim": [track_claim(track) for track in TRACKS],
    "- the premise": [PREMISE_CLAIM],
    "- the gate beyond five networks": [ensemble_claim(g) for g in ("ensembledagger",
                                                                     "thriftydagger")],
    "- the other claims": [ALL_ITERATIONS_CLAIM, WEAKNESS_CLAIM, TURN_SHARE_CLAIM,
                           STRESS_CLAIM],
}
"""Each bullet's opening words and the claims table's rows it must carry, in order."""


def readings(bullet: str) -> list[tuple[str, float, float]]:
    """Every 'verdict (mean ± half)' of a bullet, in order, as (verdict, mean, half)."""
    found = re.findall(r"((?:inconclusive at \d+ seeds)|(?:interim at \d+ of \d+ seeds)|"
                       r"(?:untestable: [^(]*?)|(?:not supported)|(?:supported)) "
                       r"\((-?[\d.]+) ± ([\d.]+)\)", bullet)
    return [(verdict, float(mean), float(half)) for verdict, mean, half in found]


def test_every_claim_of_the_table_is_in_its_group_with_its_verdict_and_interval(report):
    root = report
    table = {row["claim"]: row for row in read_csv(root / "report" / "claims_table.csv")}
    assert set(table) == {claim for claims in GROUPS.values() for claim in claims}
    block = verdicts_block(discover_runs(root, progress=False)[0], "smoke")
    heading, *bullets = block.splitlines()
    assert heading == "**Noise-injected D0 (protocol 4, `smoke/`)**:"
    assert len(bullets) == len(GROUPS)
    assert all(bullet.startswith(opening) for bullet, opening in zip(bullets, GROUPS,
                                                                     strict=True)), bullets
    for bullet, claims in zip(bullets, GROUPS.values(), strict=True):
        said = readings(bullet)  # the table's order, the table's verdicts and intervals (the
        assert [verdict for verdict, _, _ in said] == [table[c]["verdict"] for c in claims]
        for (_, mean, half), claim in zip(said, claims, strict=True):  # CSV keeps 4 decimals)
            assert abs(mean - float(table[claim]["mean"])) <= 6e-4, (claim, bullet)
            assert abs(half - float(table[claim]["ci_half"])) <= 6e-4, (claim, bullet)
    assert bullets[-1].endswith(".") and all(b.endswith(";") for b in bullets[:-1])


def test_a_clean_d0_is_named_and_the_doc_block_is_rewritten(report, tmp_path, monkeypatch,
                                                            capsys):
    root = report
    clean = tmp_path / "clean"
    shutil.copytree(root, clean, ignore=shutil.ignore_patterns("report"))
    for config in clean.glob("*/seed_*/config.yaml"):
        tree = yaml.safe_load(config.read_text())
        tree["data"].update(steering_noise=0.0, speed_noise=0.0)
        config.write_text(yaml.safe_dump(tree, sort_keys=False))
    doc = tmp_path / "README.md"
    doc.write_text(f"# x\n{begin_marker('clean', 'verdicts')}\nold\n"
                   f"{end_marker('clean', 'verdicts')}\nafter\n")
    code, out, err = call_main(monkeypatch, capsys, "report", str(clean), "--tables-only",
                               "--doc", str(doc))
    assert code == 0, err
    assert "verdicts block of clean rewritten" in out
    body = readme_blocks(doc.read_text(), "verdicts")["clean"]
    assert body.startswith("**The paper's clean D0 (protocol 4, `clean/`)**:\n- the paper's")
    assert body == verdicts_block(discover_runs(clean, progress=False)[0], "clean")
    assert doc.read_text().endswith(f"{end_marker('clean', 'verdicts')}\nafter\n")
    for other in clean.glob("*/seed_*/config.yaml"):  # BC's seeds clean, the others not
        if other.parent.parent.name != "bc":
            noisy = yaml.safe_load(other.read_text())
            noisy["data"]["speed_noise"] = 3.0
            other.write_text(yaml.safe_dump(noisy, sort_keys=False))
    runs = discover_runs(clean, progress=False)[0]
    assert verdicts_block(runs, "clean").startswith("**Mixed D0 (noise-injected and clean)")
    assert verdicts_block({}, "none") == "No runs (`none/`): no claim is measured by these runs.\n"
