"""The claims' readings are calibrated (a verdict against a claim is rare when the algorithms
are alike) and the report's bold rule never crowns a mean with fewer seeds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as scipy_stats

from sdagger_cli.report.aggregate import aggregate_table
from sdagger_cli.report.claims import (
    STRESS_CLAIM,
    all_iterations_claim,
    claims_table,
    every,
    interactive,
    single,
    straight_weakness_claim,
    stress_claim,
    verdict,
)
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import best, holm, one_sided_p
from sdagger_cli.report.stress import stress_table
from sdagger_cli.report.tables import unseen_tracks_table
from sdagger_cli.runs.records import IterationRow
from sdagger_cli.runs.rundir import RunDir

STUDIES = 200
SEEDS = 6
ITERATIONS = 10
STRESS = ("stress_tight", "stress_narrow")


def _run(algo: str, seed: int, eval_l2=(0.5,), weakness=None, tests=None, offroad=None,
         test_offroad=None) -> Run:
    rows = [IterationRow(iteration=i, eval_mean_l2=float(v), weakness=dict(weakness or {}))
            for i, v in enumerate(eval_l2)]
    summary = {"test_mean_l2": dict(tests or {})}
    if test_offroad is not None:
        summary["test"] = {t: {"mean_l2": l2, "offroad_per_km": float(test_offroad)}
                           for t, l2 in (tests or {}).items()}
    if offroad is not None:
        summary["stress"] = {t: {"offroad_per_km": float(offroad), "mean_l2": 1.0,
                                 "mean_abs_lateral_m": 0.2, "full_lap_share": 0.0}
                             for t in STRESS}
    return Run(RunDir.of(Path("/nowhere"), algo, seed), rows, summary)


# ------------------------------------------------------------------ the bold rule


def test_best_bolds_only_among_the_most_seeds_and_never_one_seed():
    # ThriftyDAgger's 0.413 at one seed is lower, EnsembleDAgger's 0.432 at six wins
    assert best([0.541, 0.432, 0.413], [6, 6, 1]) == [False, True, False]
    assert best([0.5, 0.4], [1, 1]) == [False, False]  # one seed: nothing bold
    assert best([0.5, 0.4], [6, 1]) == [False, False]  # no rival with as many seeds
    assert best([0.5, 0.5, 0.3], [3, 3, 2]) == [False, False, False]  # all equal rivals
    assert best([0.2, 0.3, 0.2], [3, 3, 3]) == [True, False, True]  # ties all bold
    assert best([0.2, 0.3, 0.4], [3, 3, 3], lower=False) == [False, False, True]
    assert best([math.nan, 0.3, 0.4], [9, 3, 3]) == [False, True, False]  # NaN competes not


def _tests_runs(values: dict[str, list[float]]) -> dict[str, list[Run]]:
    return {algo: [_run(algo, s, tests={"test1": v, "test2": v + 0.1})
                   for s, v in enumerate(vs)] for algo, vs in values.items()}


def test_tables_bold_the_lowest_mean_of_the_most_seeds_and_print_n():
    """A one-seed algorithm with a lower mean is not bold; n is beside every mean; one seed
    has no interval."""
    runs = _tests_runs({"selective": [0.50, 0.52, 0.54], "ensembledagger": [0.43, 0.44, 0.45],
                        "thriftydagger": [0.30]})
    table = unseen_tracks_table(runs)
    header = list(table.shown.columns)
    row = dict(zip(header, table.shown.iloc[0], strict=True))
    bold = dict(zip(header, table.bold[0], strict=True))
    assert row["ThriftyDAgger"] == "0.3000 (n=1)" and not bold["ThriftyDAgger"]
    assert bold["EnsembleDAgger"] and not bold["Selective SafeDAgger"]
    assert row["EnsembleDAgger"].endswith(" (n=3)") and "±" in row["EnsembleDAgger"]
    assert table.data.iloc[0]["thriftydagger_n"] == "1"
    assert table.data.iloc[0]["thriftydagger_ci95"] == ""
    assert "**0.3000" not in table.pipe_table() and "\\textbf{0.3000" not in table.latex()

    table = aggregate_table(runs)
    iqm = list(table.shown.columns).index("IQM test l2")
    winners = [table.shown.iloc[k, 0] for k in range(len(table.shown)) if table.bold[k, iqm]]
    assert winners == ["EnsembleDAgger"]
    assert list(table.data["seeds"]) == ["3", "3", "1"]
    assert table.data.iloc[2]["iqm_low"] == ""


def test_stress_table_bolds_among_the_most_seeds_and_prints_n():
    runs = {"selective": [_run("selective", s, offroad=3.0 + s) for s in range(3)],
            "bc": [_run("bc", s, offroad=5.0 + s) for s in range(3)],
            "thriftydagger": [_run("thriftydagger", 0, offroad=0.5)]}
    table = stress_table(runs)
    shown = table.shown
    assert list(shown.columns)[-1] == "n"
    offroad = list(shown.columns).index("off-road / km")
    rows = {(shown.iloc[k, 0] or "", shown.iloc[k, 1]): k for k in range(len(shown))}
    first = STRESS[0]
    assert table.bold[rows[first, "Selective SafeDAgger"], offroad]
    assert not table.bold[rows["", "ThriftyDAgger"], offroad]
    assert shown.iloc[rows["", "ThriftyDAgger"], -1] == "1"
    assert shown.iloc[rows["", "ThriftyDAgger"], offroad] == "0.50"  # no interval


# ------------------------------------------------------------------ the statistics


def test_one_sided_p_is_scipys_t_test_and_holm_steps_down():
    d = [0.1, -0.05, 0.3, 0.2]
    assert one_sided_p(d, 1) == pytest.approx(
        scipy_stats.ttest_1samp(d, 0.0, alternative="greater").pvalue)
    assert one_sided_p(d, -1) == pytest.approx(1 - one_sided_p(d, 1))
    assert math.isnan(one_sided_p([0.1], 1))
    assert (one_sided_p([0.2, 0.2], 1), one_sided_p([0.2, 0.2], -1)) == (0.0, 1.0)
    adjusted = holm([0.01, 0.04, math.nan, 0.03])
    assert adjusted[0] == pytest.approx(0.03) and math.isnan(adjusted[2])
    assert adjusted[3] == pytest.approx(0.06) and adjusted[1] == pytest.approx(0.06)
    assert holm([0.5, 0.9]) == [1.0, 1.0]  # monotone, capped at 1


# ------------------------------------------------------------------ calibration under the null


def _null_rate(study) -> tuple[int, int]:
    """(not supported, supported) over STUDIES simulated studies of ``study(rng)``."""
    rng = np.random.default_rng(20240924)
    verdicts = [study(rng).verdict for _ in range(STUDIES)]
    return verdicts.count("not supported"), verdicts.count("supported")


def _alike_iterations(rng: np.random.Generator) -> np.ndarray:
    """(seeds, iterations) paired differences of two alike algorithms: a shared seed effect
    and learning curve, independent noise."""
    shared = rng.normal(0, 0.2, (SEEDS, 1)) + np.linspace(1.0, 0.4, ITERATIONS)
    return (shared + rng.normal(0, 0.1, shared.shape)) - (
        shared + rng.normal(0, 0.1, shared.shape))


def test_all_iterations_claim_is_calibrated_when_the_algorithms_are_alike():
    against, supported = _null_rate(lambda rng: every(
        list(_alike_iterations(rng).T), -1, [f"iteration {i}" for i in range(ITERATIONS)]))
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES

    def worst_iteration(rng):  # the former reading: the worst iteration's gap per seed
        return single(_alike_iterations(rng).max(axis=1), -1)

    assert _null_rate(worst_iteration)[0] > 0.5 * STUDIES  # what this test catches


def test_all_iterations_claim_on_runs_pairs_seeds_per_iteration():
    rng = np.random.default_rng(1)
    curve = np.linspace(1.0, 0.4, 4)
    ours = [_run("selective", s, curve - 0.2 * (np.arange(4) > 0) + rng.normal(0, 0.01, 4))
            for s in range(5)]
    theirs = [_run("safedagger", s, curve + rng.normal(0, 0.01, 4)) for s in (4, 3, 2, 1, 0)]
    reading = all_iterations_claim(ours, theirs)
    assert reading.verdict == "supported" and reading.n == 5
    assert reading.mean == pytest.approx(-0.2, abs=0.03)
    worse = [_run("selective", s, curve + 0.3 * (np.arange(4) == 2) + rng.normal(0, 0.01, 4))
             for s in range(5)]
    reading = all_iterations_claim(worse, theirs)
    assert reading.verdict == "not supported" and "iteration 2" in reading.shown


def _alike_weakness(rng: np.random.Generator) -> list[np.ndarray]:
    """Per (turn, straight) pair the per-seed difference of mean weakness, six alike classes."""
    weakness = rng.uniform(0, 1, (SEEDS, ITERATIONS, 6)).mean(axis=1)
    return [weakness[:, t] - weakness[:, 4 + s] for s in range(2) for t in range(4)]


def test_straight_weakness_claim_is_calibrated_when_the_classes_are_alike():
    against, supported = _null_rate(lambda rng: every(_alike_weakness(rng), 1, ["pair"] * 8))
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES

    def lowest_margin(rng):  # the former reading: min over turns - max over straights
        weakness = rng.uniform(0, 1, (SEEDS, ITERATIONS, 6)).mean(axis=1)
        return single(weakness[:, :4].min(axis=1) - weakness[:, 4:].max(axis=1), 1)

    assert _null_rate(lowest_margin)[0] > 0.5 * STUDIES


def test_straight_weakness_claim_on_runs():
    low = {"LL": 0.5, "HL": 0.4, "LR": 0.6, "HR": 0.45}
    runs = [_run("selective", s, (0.5,) * 3, {**low, "LS": 0.05 + 0.01 * s, "HS": 0.1 - 0.01 * s})
            for s in range(4)]
    assert straight_weakness_claim(runs).verdict == "supported"
    runs = [_run("selective", s, (0.5,) * 3, {**low, "LS": 0.8 + 0.01 * s, "HS": 0.1})
            for s in range(4)]
    reading = straight_weakness_claim(runs)
    assert reading.verdict == "not supported" and "LS" in reading.shown


@pytest.mark.parametrize("side", [1, -1])
def test_one_difference_claims_are_calibrated_under_their_null(side):
    """Test-track l2 (paired difference of alike algorithms) and the turn share (queries
    spread evenly over the six unsafe classes: share 2/3)."""
    against, supported = _null_rate(lambda rng: single(
        rng.normal(0, 0.05, SEEDS) - rng.normal(0, 0.05, SEEDS), side))
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES

    def even_queries(rng):
        turns = rng.multinomial(300, [1 / 6] * 6, SEEDS)[:, :4].sum(axis=1)
        return single(turns / 300 - 2 / 3, side)

    against, supported = _null_rate(even_queries)
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES


@pytest.mark.parametrize("mean, half, n, positive, expected", [
    (0.2, 0.1, 5, True, "supported"), (-0.2, 0.1, 5, True, "not supported"),
    (0.05, 0.1, 5, True, "inconclusive at 5 seeds"), (-0.2, 0.1, 5, False, "supported"),
    (0.3, float("nan"), 1, True, "inconclusive at 1 seed"),
])
def test_verdict_words(mean, half, n, positive, expected):
    assert verdict(mean, half, n, positive) == expected


# ------------------------------------------------------------------ the stress claim

ALGOS = ("selective", "safedagger", "dagger", "bc", "hgdagger")
STRESS_SEEDS = 4


def _stress_runs(offroad, noise: float = 0.3) -> dict[str, list[Run]]:
    rng = np.random.default_rng(3)
    return {algo: [_run(algo, s, offroad=offroad(algo) + noise * rng.normal())
                   for s in range(STRESS_SEEDS)] for algo in ALGOS}


def test_the_interactive_methods_are_every_gated_algorithm_present():
    runs = {algo: [] for algo in ALGOS}
    assert interactive(runs) == ["selective", "safedagger", "hgdagger"]


def test_stress_claim_supported_on_a_clear_difference_not_when_alike():
    clear = _stress_runs(lambda algo: 8.0 if algo in ("bc", "dagger") else 4.0)
    reading = stress_claim(clear)
    assert reading.verdict == "supported" and reading.n == STRESS_SEEDS
    reading = stress_claim(_stress_runs(lambda algo: 4.0 if algo in ("bc", "dagger") else 8.0))
    assert reading.verdict == "not supported"
    identical = stress_claim(_stress_runs(lambda algo: 6.0, noise=0.0))
    assert identical.verdict == f"inconclusive at {STRESS_SEEDS} seeds"
    assert identical.mean == 0.0
    one_seed = {**clear, "hgdagger": clear["hgdagger"][:1]}  # a method at one seed
    assert stress_claim(one_seed).verdict == "inconclusive at 1 seed"
    assert stress_claim({"selective": clear["selective"]}) is None  # no BC or DAgger


def test_stress_claim_is_calibrated_when_every_method_is_alike():
    """Six interactive methods and the two baselines, one distribution (a seed effect plus
    noise): each pair's paired difference has mean zero."""
    def study(rng):
        offroad = rng.normal(8, 2, (SEEDS, 1)) + rng.normal(0, 1, (SEEDS, 8))
        pairs = [offroad[:, m] - offroad[:, b] for m in range(6) for b in (6, 7)]
        return every(pairs, -1, ["pair"] * len(pairs))

    against, supported = _null_rate(study)
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES


def test_claims_table_has_the_stress_row():
    runs = _stress_runs(lambda algo: 8.0 if algo in ("bc", "dagger") else 4.0)
    for algo_runs in runs.values():
        for run in algo_runs:
            run.summary["test_mean_l2"] = {"test1": 0.5}
    data = claims_table(runs).data
    row = data[data["claim"] == STRESS_CLAIM].iloc[0]
    assert row["verdict"] == "supported" and row["n"] == str(STRESS_SEEDS)
    assert float(row["mean"]) == pytest.approx(-4.0, abs=1.0)
    verdicts = {"supported", "not supported", "inconclusive at 0 seeds",
                f"inconclusive at {STRESS_SEEDS} seeds",
                # the constructed Selective and SafeDAgger runs are the same run at every seed
                f"untestable: identical row for row at seeds 0-{STRESS_SEEDS - 1}"}
    assert set(data["verdict"]) <= verdicts


# ------------------------------------------------------------------ the premise: DAgger beats BC


def _premise_runs(dagger_shift: float, seeds: int = 4, noise: float = 0.05,
                  l2_shift: float | None = None):
    """DAgger and BC per seed: test-track l2 (two tracks) and test-track off-road/km with a
    shared seed effect; ``dagger_shift`` moves DAgger's off-road and (unless ``l2_shift``
    says otherwise) its l2. The stress suite's off-road rate moves the other way, which the
    premise must not read."""
    rng = np.random.default_rng(5)
    runs = {"dagger": [], "bc": []}
    for s in range(seeds):
        base = rng.normal(0.5, 0.1)
        for algo in runs:
            shift = dagger_shift if algo == "dagger" else 0.0
            l2 = base + (shift if l2_shift is None else l2_shift * (algo == "dagger"))
            l2 += noise * rng.normal()
            off = max(0.0, 8 * base + 10 * shift + 10 * noise * rng.normal())
            runs[algo].append(_run(algo, s, tests={"test1": l2, "test2": l2 + 0.2},
                                   test_offroad=off, offroad=max(0.0, 8 * base - 10 * shift)))
    return runs


def test_the_premise_is_read_on_test_l2_or_test_offroad_and_in_the_claims_table():
    from sdagger_cli.report.claims import PREMISE_CLAIM, premise_claim

    better = _premise_runs(-0.3)
    reading = premise_claim(better["dagger"], better["bc"])
    assert reading.verdict == "supported" and reading.n == 4 and "Holm over 2" in reading.shown
    worse = _premise_runs(0.3)
    assert premise_claim(worse["dagger"], worse["bc"]).verdict == "not supported"
    offroad_only = _premise_runs(-0.3, l2_shift=0.0)  # the l2 alike, off-road lower
    reading = premise_claim(offroad_only["dagger"], offroad_only["bc"])
    assert reading.verdict == "supported" and "test-track off-road/km" in reading.shown
    alike = _premise_runs(0.0, noise=0.0)
    assert premise_claim(alike["dagger"], alike["bc"]).verdict == "inconclusive at 4 seeds"
    one = premise_claim(better["dagger"][:1], better["bc"][:1])
    assert one.verdict == "inconclusive at 1 seed"
    table = claims_table(better)  # no Selective runs: the premise alone, no stress claim
    assert list(table.data["claim"]) == [PREMISE_CLAIM]
    assert list(table.data["verdict"]) == ["supported"]


def test_the_premise_is_calibrated_when_dagger_and_bc_are_alike():
    """Null: test-track l2 and stress off-road of DAgger and BC from one distribution, the two
    measures correlated through the seed; each verdict in at most 5% of 200 studies."""
    from sdagger_cli.report.claims import any_of

    def study(rng):
        seed = rng.normal(0, 1, (SEEDS, 1))
        l2 = 0.5 + 0.1 * seed + rng.normal(0, 0.05, (SEEDS, 2))
        offroad = 8 + 2 * seed + rng.normal(0, 1, (SEEDS, 2)) + 5 * (l2 - 0.5)
        return any_of([l2[:, 0] - l2[:, 1], offroad[:, 0] - offroad[:, 1]], -1, ["l2", "off"])

    against, supported = _null_rate(study)
    assert against <= 0.05 * STUDIES and supported <= 0.05 * STUDIES


# ------------------------------------------------------------------ one family, one rule


STUDIES_PER_CHECK = 24
"""Simulated studies in the one-verdict check: 48 comparisons (it asserts that they reach all
three verdicts; 60 studies took two and a half times as long)."""


def test_the_claims_and_the_paired_table_give_one_verdict_for_selective_against_safedagger():
    """Over studies of 3 to 8 seeds, with Selective shifted against SafeDAgger by nothing, a
    little or a lot on each track (and two more algorithms beside them), the claims table's
    verdict per track is the paired table's for the same comparison; the studies reach every
    verdict, so a rule that differed would show."""
    from sdagger_cli.report.paired import paired_table

    rng = np.random.default_rng(11)
    words = {"Selective lower": "supported", "Selective higher": "not supported"}
    seen = set()
    for _ in range(STUDIES_PER_CHECK):
        seeds = int(rng.integers(3, 9))
        shifts = rng.choice([-0.3, -0.08, 0.0, 0.08, 0.3], size=2)
        runs = {algo: [] for algo in ("selective", "safedagger", "dagger", "bc")}
        for s in range(seeds):
            base = rng.normal(0.5, 0.1, size=2)
            for algo in runs:
                shift = shifts if algo == "selective" else 0.0
                l2 = base + shift + rng.normal(0, 0.08, size=2)
                runs[algo].append(_run(algo, s, tests={"test1": l2[0], "test2": l2[1]}))
        claims = {row["claim"]: row["verdict"] for _, row in claims_table(runs).data.iterrows()}
        table = paired_table(runs).data
        for track in ("test1", "test2"):
            row = table[(table["track"] == track) & (table["algo"] == "safedagger")].iloc[0]
            claim = claims[f"Selective's {track} l2 below SafeDAgger's"]
            assert claim == words.get(row["verdict"], row["verdict"]), (track, claim, row)
            seen.add(claim.split(" at ")[0])
    assert seen == {"supported", "not supported", "inconclusive"}


# ------------------------------------------------------------------ the gate against its ensemble


def _ensemble_runs(rng: np.random.Generator, shifts: dict[str, float], seeds: int = SEEDS,
                   noise: float = 0.08) -> dict[str, list[Run]]:
    """The gated ensembles, DAgger x5 and the baselines per seed: a shared seed effect on two
    tracks, ``shifts[algo]`` added to an algorithm's l2, independent noise."""
    runs = {algo: [] for algo in ("ensembledagger", "thriftydagger", "dagger_x5", "bc_x5",
                                  "dagger", "bc", "selective")}
    for s in range(seeds):
        base = rng.normal(0.5, 0.1, size=2)
        for algo in runs:
            l2 = base + shifts.get(algo, 0.0) + rng.normal(0, noise, size=2)
            runs[algo].append(_run(algo, s, tests={"test1": l2[0], "test2": l2[1]}))
    return runs


def test_each_gate_is_read_against_dagger_x5_and_the_controls_are_no_interactive_method():
    from sdagger_cli.report.claims import ensemble_claim, ensemble_claims
    from sdagger_cli.report.paired import beyond_paper

    runs = _ensemble_runs(np.random.default_rng(3), {"ensembledagger": -0.3,
                                                     "thriftydagger": 0.3})
    readings = ensemble_claims(runs)
    assert [readings[g].verdict for g in ("ensembledagger", "thriftydagger")] == [
        "supported", "not supported"]
    assert readings["ensembledagger"].mean == pytest.approx(-0.3, abs=0.1)
    assert "Holm p" in readings["ensembledagger"].shown and "over 2" in \
        readings["ensembledagger"].shown
    claims = {row["claim"]: row["verdict"] for _, row in claims_table(runs).data.iterrows()}
    assert claims[ensemble_claim("ensembledagger")] == "supported"
    assert claims[ensemble_claim("thriftydagger")] == "not supported"
    # BC x5 and DAgger x5 are baselines with five networks: no interactive method, and not in
    # the beyond-the-paper family, whose Holm correction they would widen
    assert interactive(runs) == ["ensembledagger", "thriftydagger", "selective"]
    assert beyond_paper(runs) == ["thriftydagger"]
    no_control = {algo: r for algo, r in runs.items() if algo != "dagger_x5"}
    assert ensemble_claims(no_control) == {}
    assert not any("gate adds" in c for c in claims_table(no_control).data["claim"])


def test_the_ensemble_family_is_calibrated_when_the_gates_add_nothing():
    """Null: both gated ensembles and DAgger x5 from one distribution (a seed effect shared by
    the three), read as ensemble_claims reads them: a verdict on either row (the family) in at
    most 5% of 1000 studies, give or take three binomial standard deviations (71). Reading each
    row at 5% without Holm's correction decides in about 9.5% of them, and fails."""
    from sdagger_cli.report.paired import family_verdicts, paired_values

    rng, studies, decided = np.random.default_rng(8), 1000, 0
    for _ in range(studies):
        base = rng.normal(0.5, 0.1, (SEEDS, 2))
        l2 = {algo: dict(enumerate((base + rng.normal(0, 0.08, base.shape)).mean(axis=1)))
              for algo in ("ensembledagger", "thriftydagger", "dagger_x5")}
        results = [paired_values(l2[gate], l2["dagger_x5"])
                   for gate in ("ensembledagger", "thriftydagger")]
        decided += any(not words.startswith("inconclusive")
                       for _, words in family_verdicts(results, ["E", "T"]))
    assert decided <= 0.05 * studies + 3 * math.sqrt(studies * 0.05 * 0.95)
