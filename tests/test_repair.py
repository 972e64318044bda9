"""Labels to repair (report.repair): labels counted to the first pi_i below the target, the
own-drive labels included; a run that never gets there is censored, never counted as
reached; Selective against SafeDAgger by the sign test."""

from __future__ import annotations

import pytest

from sdagger_cli.report.read import Run
from sdagger_cli.report.repair import (
    REPAIR_TARGET_L2,
    _median,
    labels_to_repair,
    repair_table,
    sign_test,
)
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir

T = 320


def run(tmp_path, algo, seed, eval_l2, detector_labels=0) -> Run:
    rows = [IterationRow(iteration=i, queries=T - detector_labels if i else 0,
                         detector_labels=detector_labels if i else 0, eval_mean_l2=l2)
            for i, l2 in enumerate(eval_l2)]
    return Run(RunDir.of(tmp_path, algo, seed), rows, {})


def test_labels_are_counted_to_the_first_pi_i_below_the_target(tmp_path):
    above, below = REPAIR_TARGET_L2 + 1, REPAIR_TARGET_L2 - 0.01
    assert labels_to_repair(run(tmp_path, "dagger", 0, [above, above, below, above])) == \
        (2 * T, True)
    assert labels_to_repair(run(tmp_path, "dagger", 1, [below, above])) == (0, True)
    assert labels_to_repair(run(tmp_path, "safedagger", 0, [above, below],
                                detector_labels=50)) == (T, True)  # own-drive labels count
    assert labels_to_repair(run(tmp_path, "bc", 0, [above] * 4)) == (3 * T, False)
    assert labels_to_repair(run(tmp_path, "bc", 1, [above, REPAIR_TARGET_L2])) == (T, False)


def test_a_censored_seed_is_never_a_reached_one():
    assert _median([(100, True), (200, True), (300, False)]) == "200"
    assert _median([(100, True), (900, False), (300, False)]) == "not reached"
    assert _median([(100, True), (300, True)]) == "200"


def test_the_sign_test_counts_a_seed_for_whoever_got_there_with_fewer_labels():
    ours = {0: (320, True), 1: (640, True), 2: (960, True), 3: (3200, False), 4: (640, True),
            5: (320, True), 6: (320, True), 7: (640, True)}
    theirs = {0: (640, True), 1: (3200, False), 2: (1280, True), 3: (3200, False),
              4: (640, True), 5: (960, True), 6: (3200, False), 7: (960, True), 8: (0, True)}
    wins, losses, ties, p = sign_test(ours, theirs)
    assert (wins, losses, ties) == (6, 0, 2)  # seed 8: Selective has no run there
    assert p == pytest.approx(2 * 0.5 ** 6)


def test_the_table_shows_each_seed_and_the_pairing(tmp_path):
    above, below = REPAIR_TARGET_L2 + 1, REPAIR_TARGET_L2 - 0.01
    runs = {"selective": [run(tmp_path, "selective", s, [above, below]) for s in range(3)],
            "safedagger": [run(tmp_path, "safedagger", s, [above, above]) for s in range(3)]}
    table = repair_table(runs)
    assert list(table.shown["per seed"]) == ["0: 320, 1: 320, 2: 320", "0: >320, 1: >320, 2: >320"]
    assert list(table.shown["reached"]) == ["3 of 3", "0 of 3"]
    assert "Selective fewer labels in 3 seeds, SafeDAgger in 0" in table.notes[1]
    assert "p 0.250: inconclusive" in table.notes[1]
