"""Paired statistics on the unseen test tracks: against Selective SafeDAgger per track
(:func:`paired_table`), and the three algorithms beyond the paper against the paper's four
DAgger variants (:func:`beyond_table`).

The seeds are paired: for one seed every algorithm starts from the same D0 and pi_0, so the
comparison that the paper's claim needs is the per-seed difference d_s = l2(Selective) -
l2(other) on each test track (negative: Selective drives closer to the expert). Over the
seeds both algorithms finished: the mean difference with its two-sided 95% Student-t interval
(stats.mean_ci), the paired t-test (of d against 0, the same as scipy's ttest_rel; it assumes
the differences are roughly normal) and the Wilcoxon signed-rank test (scipy.stats.wilcoxon,
which does not).

The table holds two pre-declared families (:data:`PAPER_FAMILY`): the paper's claim, Selective
against SafeDAgger on each track, and Selective against every other algorithm on each track. A
verdict is read from the paired t-test's p after Holm's step-down correction within its family
(stats.holm): "Selective lower/higher" needs a Holm-adjusted p below 0.05, which implies that
the unadjusted 95% interval, printed beside it, excludes zero. The claims table reads the
paper's family with the same rule (report.claims.track_claims), so the two tables give one
verdict for one comparison. Null: every comparison's mean difference is zero; then the chance
that any row of a family gets a verdict is at most 5%, where reading each unadjusted interval
of 18 alike comparisons gave one in 108 of 200 simulated studies (the calibration test).
Otherwise the verdict reads "inconclusive at n seeds".
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats as scipy_stats

from sdagger_cli.report.fmt import fmt_ci, fmt_float
from sdagger_cli.report.names import display_name, is_control
from sdagger_cli.report.read import Run, tested_tracks
from sdagger_cli.report.stats import (
    NAN,
    holm,
    inconclusive,
    interval_side,
    mean_ci,
    one_sided_p,
)
from sdagger_cli.report.table import Table, frame

REFERENCE = "selective"
FAMILY_ALPHA = 0.05
"""The family-wise error rate of the table's verdicts (Holm-adjusted p below it)."""


@dataclass(frozen=True)
class Paired:
    """The paired comparison of the reference against one algorithm on one track."""

    differences: tuple[float, ...]
    """d_s = reference - other, one per paired seed, in seed order."""
    mean: float
    half_width: float
    t_p: float
    """Two-sided p of the paired t-test; NaN below 2 seeds or when every d_s is the same."""

    @property
    def n(self) -> int:
        return len(self.differences)

    @functools.cached_property
    def wilcoxon_p(self) -> float:
        """Two-sided p of the Wilcoxon signed-rank test; NaN below 2 seeds, 1 when all d_s =
        0 (computed when asked: scipy's test costs more than the rest of the comparison)."""
        d = np.asarray(self.differences)
        if len(d) < 2:
            return NAN
        return 1.0 if not d.any() else float(scipy_stats.wilcoxon(d).pvalue)

    def verdict(self, adjusted_p: float, who: str = "Selective") -> str:
        """``who`` lower or higher when the Holm-adjusted p of the family is below
        FAMILY_ALPHA (and so the 95% interval excludes zero), else inconclusive."""
        side = interval_side(self.mean, self.half_width, self.n)
        if not (math.isfinite(adjusted_p) and adjusted_p < FAMILY_ALPHA):
            side = 0
        return {-1: f"{who} lower", 1: f"{who} higher"}.get(side, inconclusive(self.n))


def paired(reference: list[Run], other: list[Run], track: str) -> Paired:
    """The per-seed differences of ``track``'s test l2 over the seeds both have finished."""
    ours = {run.seed: run.summary["test_mean_l2"].get(track, NAN) for run in reference}
    theirs = {run.seed: run.summary["test_mean_l2"].get(track, NAN) for run in other}
    return paired_values(ours, theirs)


def paired_values(ours: dict[int, float], theirs: dict[int, float]) -> Paired:
    """The comparison of two {seed: value} maps over the seeds where both are finite."""
    differences = tuple(float(ours[s]) - float(theirs[s]) for s in sorted(ours.keys() & theirs)
                        if math.isfinite(ours[s]) and math.isfinite(theirs[s]))
    mean, half, _ = mean_ci(differences)
    t_p = NAN
    if len(differences) >= 2:
        d = np.asarray(differences)
        if np.ptp(d) > 1e-9 * np.abs(d).max():  # equal up to rounding: no t statistic
            t_p = min(1.0, 2 * min(one_sided_p(differences, 1), one_sided_p(differences, -1)))
    return Paired(differences, mean, half, t_p)


def family_verdicts(results: list[Paired],
                    who: list[str] | None = None) -> list[tuple[float, str]]:
    """(Holm-adjusted p, verdict) of each comparison, the list being one family (module
    doc); ``who``: each comparison's first algorithm, as its verdict names it (Selective)."""
    adjusted = holm([result.t_p for result in results])
    names = who or ["Selective"] * len(results)
    return [(p, result.verdict(p, name))
            for result, p, name in zip(results, adjusted, names, strict=True)]


def _comparison_rows(rows: list[tuple[str, str, str, str, Paired]],
                     verdicts: list[tuple[float, str]]) -> tuple[list, list, list]:
    """(shown, data, bold) of a family's rows, each given as (its two shown key cells, its two
    CSV key cells, its comparison), beside its (Holm p, verdict): a verdict is bold."""
    shown, data, bold = [], [], []
    for (*keys_shown, key_a, key_b, result), (holm_p, verdict) in zip(rows, verdicts,
                                                                      strict=True):
        shown.append([*keys_shown, str(result.n), fmt_ci(result.mean, result.half_width, 4),
                      fmt_float(result.t_p, 3), fmt_float(holm_p, 3),
                      fmt_float(result.wilcoxon_p, 3), verdict])
        bold.append([False] * 7 + [not verdict.startswith("inconclusive")])
        data.append([key_a, key_b, str(result.n), fmt_float(result.mean, 4),
                     fmt_float(result.half_width, 4), fmt_float(result.t_p, 4),
                     fmt_float(holm_p, 4), fmt_float(result.wilcoxon_p, 4), verdict])
    return shown, data, bold


PAPER_FAMILY = "safedagger"
"""The algorithm whose rows against Selective are the paper's claim, a family of their own
(one per track); every other algorithm's rows are the second family (module doc)."""


def within_families(rows: list[tuple[str, Paired]]) -> list[tuple[float, str]]:
    """(Holm p, verdict) of each (algorithm, comparison), Holm within the algorithm's family
    (:data:`PAPER_FAMILY`'s rows, or every other row), in the rows' order."""
    out: list[tuple[float, str] | None] = [None] * len(rows)
    for in_paper in (True, False):
        members = [k for k, (algo, _) in enumerate(rows) if (algo == PAPER_FAMILY) == in_paper]
        for k, reading in zip(members, family_verdicts([rows[k][1] for k in members]),
                              strict=True):
            out[k] = reading
    return out  # type: ignore[return-value]


def paired_table(runs: dict[str, list[Run]]) -> Table:
    """Per test track and algorithm: Selective minus it, paired over seeds (module doc)."""
    tracks = tested_tracks(runs[REFERENCE])
    others = [algo for algo in runs if algo != REFERENCE]
    header = ["Track", "Algorithm", "paired seeds", f"{display_name(REFERENCE)} − it",
              "paired t p", "Holm p", "Wilcoxon p", "verdict"]
    csv_header = ["track", "algo", "n", "diff_mean", "diff_ci95", "t_p", "holm_p",
                  "wilcoxon_p", "verdict"]
    rows = [(track, position, algo, paired(runs[REFERENCE], runs[algo], track))
            for track in tracks for position, algo in enumerate(others)]
    verdicts = within_families([(algo, result) for _, _, algo, result in rows])
    shown, data, bold = _comparison_rows(
        [(track if position == 0 else "", display_name(algo), track, algo, result)
         for track, position, algo, result in rows], verdicts)
    notes = [
        f"Paired over seeds (one D0 and pi_0 per seed): the per-seed difference of test-track "
        f"mean l2, {display_name(REFERENCE)} minus the algorithm (negative: "
        f"{display_name(REFERENCE)} is closer to the expert); mean ± half-width of the 95% "
        "t-interval, the paired t-test (assumes roughly normal differences) and the Wilcoxon "
        "signed-rank test (scipy.stats), two-sided. Two families: the rows against "
        f"{display_name(PAPER_FAMILY)} (the paper's claim, read the same way in the claims "
        "table) and the rows against every other algorithm; a verdict (bold) needs the "
        "paired t p after Holm's correction within its family (Holm p) below 0.05; "
        "otherwise it is inconclusive at that many seeds. The intervals are per comparison, "
        "not adjusted.",
    ]
    return Table("paired_table", f"Paired differences against {display_name(REFERENCE)}",
                 notes, frame(header, shown), frame(csv_header, data),
                 bold=np.array(bold, dtype=bool) if bold else None)


PAPER_VARIANTS = ("selective", "safedagger", "ensembledagger", "dagger")
"""The paper's four DAgger variants (its fifth algorithm, BC, does not interact)."""
PAPER_ALGOS = (*PAPER_VARIANTS, "bc")
"""The paper's five; every other registered algorithm is beyond the paper."""


def mean_test_l2(run: Run) -> float:
    """The run's test-track l2, mean over its test tracks (NaN without any)."""
    values = [v for v in run.summary["test_mean_l2"].values() if math.isfinite(v)]
    return float(np.mean(values)) if values else NAN


def mean_over_tracks(tested: dict, key: str) -> float:
    """``key`` of per-track evaluations (track -> result), mean over the tracks (NaN without
    any, or where a track lacks it)."""
    values = [result.get(key) for result in tested.values()]
    if not values or any(v is None or not math.isfinite(v) for v in values):
        return NAN
    return float(np.mean(values))


def selected_mean(rule: str, key: str) -> Callable[[Run], float]:
    """A run's ``key`` of the test evaluations of the pi_i ``rule`` chose, mean over the test
    tracks (NaN where the run has no selections, or a track lacks the key)."""
    def value(run: Run) -> float:
        entry = run.summary.get("selections", {}).get(rule)
        return NAN if entry is None else mean_over_tracks(entry["test"], key)
    return value


def mean_test(key: str):
    """A run's test evaluations' ``key`` (e.g. ``offroad_per_km``), mean over its test tracks
    (:func:`mean_over_tracks`)."""
    return lambda run: mean_over_tracks(run.summary.get("test") or {}, key)


def has_beyond(runs: dict[str, list[Run]]) -> bool:
    """Whether the tree holds an algorithm beyond the paper and one of the paper's variants."""
    return (bool(beyond_paper(runs)) and any(algo in runs for algo in PAPER_VARIANTS))


def beyond_paper(runs: dict[str, list[Run]]) -> list[str]:
    """The tree's algorithms beyond the paper's five, controls (BC x5, DAgger x5) not among
    them: they are the claims table's ensemble family (report.claims.ensemble_claims)."""
    return [algo for algo in runs if algo not in PAPER_ALGOS and not is_control(algo)]


def beyond_table(runs: dict[str, list[Run]]) -> Table:
    """What the algorithms beyond the paper add over the paper's four variants under the same
    budget: each against each, the per-seed difference of test-track l2 (mean over the
    tracks), paired over the seeds both finished; one Holm family over every row."""
    beyond = beyond_paper(runs)
    variants = [algo for algo in PAPER_VARIANTS if algo in runs]
    rows = [(algo, position, variant,
             paired_values({run.seed: mean_test_l2(run) for run in runs[algo]},
                           {run.seed: mean_test_l2(run) for run in runs[variant]}))
            for algo in beyond for position, variant in enumerate(variants)]
    verdicts = family_verdicts([result for *_, result in rows],
                               [display_name(algo) for algo, *_ in rows])
    header = ["Algorithm", "against", "paired seeds", "it − the paper's", "paired t p",
              "Holm p", "Wilcoxon p", "verdict"]
    csv_header = ["algo", "against", "n", "diff_mean", "diff_ci95", "t_p", "holm_p",
                  "wilcoxon_p", "verdict"]
    shown, data, bold = _comparison_rows(
        [(display_name(algo) if position == 0 else "", display_name(variant), algo, variant,
          result) for algo, position, variant, result in rows], verdicts)
    notes = [
        "What each algorithm beyond the paper adds over the paper's DAgger variants under the "
        "same budget: per seed, its test-track mean l2 (averaged over the unseen tracks) minus "
        "the paper's algorithm's (negative: closer to the expert), paired over the seeds both "
        "finished; mean ± half-width of the 95% t-interval, the paired t-test and the Wilcoxon "
        "signed-rank test, two-sided. One family: a verdict (bold) needs the paired t p after "
        "Holm's correction over every row below 0.05; otherwise it is inconclusive at that "
        "many seeds.",
    ]
    return Table("beyond_table", "Beyond the paper: each against the paper's DAgger variants",
                 notes, frame(header, shown), frame(csv_header, data),
                 bold=np.array(bold, dtype=bool) if bold else None)
