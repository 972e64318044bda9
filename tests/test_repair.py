"""Labels to repair (report.repair): the target is the folder's own median last iterate; a run
is repaired at the first pi_i below it whose next iterate is too, or which is the selected
policy, the own-drive labels counted; a run that never gets there is censored, never counted
as reached; the share of the random-to-oracle gap; sign tests between paired seeds."""

from __future__ import annotations

import pytest

from sdagger_cli.report.read import Run
from sdagger_cli.report.repair import (
    _median,
    gap_shares,
    labels_to_repair,
    repair_table,
    repair_target,
    sign_test,
)
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir

T = 320
TARGET = 0.5
ABOVE, BELOW = TARGET + 1, TARGET - 0.01


def run(tmp_path, algo, seed, eval_l2, detector_labels=0, best=None, test_l2=None) -> Run:
    rows = [IterationRow(iteration=i, queries=T - detector_labels if i else 0,
                         detector_labels=detector_labels if i else 0, eval_mean_l2=l2)
            for i, l2 in enumerate(eval_l2)]
    summary = {} if best is None else {"best_iteration": float(best)}
    if test_l2 is not None:
        summary["test_mean_l2"] = {"test1": test_l2 - 0.25, "test2": test_l2 + 0.25}
    return Run(RunDir.of(tmp_path, algo, seed), rows, summary)


def test_the_target_is_daggers_median_last_iterate_else_the_folders_controls_left_out(tmp_path):
    runs = {"dagger": [run(tmp_path, "dagger", 0, [9.0, 0.2]),
                       run(tmp_path, "dagger", 1, [0.1, 0.7])],
            "selective": [run(tmp_path, "selective", 0, [0.0, 0.4])],
            "bc": [run(tmp_path, "bc", 0, [0.3, 0.9]), run(tmp_path, "bc", 1, [0.3, 0.6])],
            "dagger_x5": [run(tmp_path, "dagger_x5", 0, [0.3, 0.01]),
                          run(tmp_path, "dagger_x5", 1, [0.3, 0.02])]}
    assert repair_target(runs) == pytest.approx(0.45)  # DAgger's 0.2 and 0.7
    del runs["dagger"]
    assert repair_target(runs) == pytest.approx(0.6)  # 0.4, 0.6, 0.9; the control left out
    controls = {"dagger_x5": runs["dagger_x5"]}
    assert repair_target(controls) == pytest.approx(0.015)
    table = repair_table(runs)
    assert "0.6000" in table.notes[0] and "3 runs" in table.notes[0]
    assert "controls left out" in table.notes[0]
    assert set(table.data["target_l2"]) == {"0.600000"}


def test_labels_are_counted_to_the_first_pi_i_below_the_target_and_its_successor(tmp_path):
    assert labels_to_repair(run(tmp_path, "dagger", 0, [ABOVE, BELOW, BELOW, ABOVE]),
                            TARGET) == (T, True)
    assert labels_to_repair(run(tmp_path, "dagger", 2, [ABOVE, BELOW, ABOVE, BELOW, BELOW]),
                            TARGET) == (3 * T, True)  # the first of two in a row
    assert labels_to_repair(run(tmp_path, "dagger", 1, [BELOW, BELOW]), TARGET) == (0, True)
    assert labels_to_repair(run(tmp_path, "safedagger", 0, [ABOVE, BELOW, BELOW],
                                detector_labels=50), TARGET) == (T, True)  # own-drive labels
    assert labels_to_repair(run(tmp_path, "bc", 0, [ABOVE] * 4), TARGET) == (3 * T, False)
    assert labels_to_repair(run(tmp_path, "bc", 1, [ABOVE, TARGET, TARGET]), TARGET) == \
        (2 * T, False)


def test_a_single_dip_that_the_next_iterate_undoes_is_no_repair(tmp_path):
    dip = run(tmp_path, "dagger", 0, [ABOVE, BELOW, ABOVE, ABOVE], best=3)
    assert labels_to_repair(dip, TARGET) == (3 * T, False)
    last = run(tmp_path, "dagger", 1, [ABOVE, ABOVE, BELOW], best=0)  # pi_N: no successor
    assert labels_to_repair(last, TARGET) == (2 * T, False)


def test_the_selected_pi_i_below_the_target_is_repaired(tmp_path):
    selected = run(tmp_path, "dagger", 0, [ABOVE, BELOW, ABOVE, BELOW, ABOVE], best=3)
    assert labels_to_repair(selected, TARGET) == (3 * T, True)  # pi_1 a dip, pi_3 selected
    assert labels_to_repair(run(tmp_path, "dagger", 1, [ABOVE, ABOVE, BELOW], best=2),
                            TARGET) == (2 * T, True)
    above = run(tmp_path, "dagger", 2, [ABOVE, BELOW, ABOVE, ABOVE], best=2)
    assert labels_to_repair(above, TARGET) == (3 * T, False)  # selected, but above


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


def test_the_gap_share_places_each_algorithm_between_random_and_oracle(tmp_path):
    runs = {"random": [run(tmp_path, "random", s, [1.0], test_l2=v) for s, v in
                       enumerate([1.9, 2.1])],
            "oracle": [run(tmp_path, "oracle", 0, [1.0], test_l2=1.0)],
            "selective": [run(tmp_path, "selective", s, [1.0], test_l2=v) for s, v in
                          enumerate([1.2, 1.8])]}
    shares = gap_shares(runs)
    assert shares["selective"] == pytest.approx(0.5)
    assert (shares["random"], shares["oracle"]) == (pytest.approx(0.0), pytest.approx(1.0))
    assert list(repair_table(runs).shown["gap closed"]) == ["0.00", "1.00", "0.50"]
    assert gap_shares({"random": runs["random"], "selective": runs["selective"]}) == {}
    worse = {**runs, "oracle": [run(tmp_path, "oracle", 0, [1.0], test_l2=2.5)]}
    assert gap_shares(worse) == {}
    assert set(repair_table(worse).shown["gap closed"]) == {"–"}


def test_the_table_shows_each_seed_and_each_pairing_that_ran(tmp_path):
    selective = [run(tmp_path, "selective", s, [ABOVE, BELOW, BELOW, ABOVE, ABOVE])
                 for s in range(3)]
    safedagger = [run(tmp_path, "safedagger", s, [ABOVE, ABOVE, ABOVE, ABOVE, ABOVE])
                  for s in range(3)]
    random = [run(tmp_path, "random", s, [ABOVE, ABOVE, ABOVE, BELOW, BELOW])
              for s in range(3)]
    table = repair_table({"selective": selective, "safedagger": safedagger})
    assert float(table.data["target_l2"][0]) == ABOVE  # 3 of the 6 last iterates below
    table = repair_table({"selective": selective, "safedagger": safedagger, "random": random})
    assert list(table.shown["per seed"]) == ["0: 320, 1: 320, 2: 320",
                                             "0: >1280, 1: >1280, 2: >1280",
                                             "0: 960, 1: 960, 2: 960"]
    assert list(table.shown["reached"]) == ["3 of 3", "0 of 3", "3 of 3"]
    sign = [note for note in table.notes if "sign test" in note]
    assert len(sign) == 3
    assert "Selective SafeDAgger fewer labels in 3 seeds, SafeDAgger in 0" in sign[0]
    assert "p 0.250: inconclusive" in sign[0]
    assert "SafeDAgger fewer labels in 0 seeds, Random gate in 3" in sign[1]
    assert "Selective SafeDAgger fewer labels in 3 seeds, Random gate in 0" in sign[2]
