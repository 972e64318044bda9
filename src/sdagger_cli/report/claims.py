"""The claims table: one row per claim of the paper (and one of ours, on the stress suite),
with what the runs measure and a verdict.

A claim is read from per-seed numbers, paired by seed where two algorithms are compared
(one D0 and pi_0 per seed). The verdicts, the same words for every claim:

- "supported": the data show the claim at the 5% level, 2.5% on the claim's side;
- "not supported": the data contradict it at that level (they show the opposite);
- "inconclusive at n seeds": neither (always at one seed), n the fewest seeds any of its
  comparisons has;
- "no <algorithm> runs": what it needs is not in the results tree.

A claim about one difference (:func:`single`) is decided by the 95% Student-t interval of
its per-seed values (stats.mean_ci): supported or not supported when the interval lies on
one side of zero. Under the claim's null (the difference has mean zero) each verdict other
than inconclusive comes out in 2.5% of studies, the normal approximation granted.

A claim about every one of several comparisons (:func:`every`: every iteration, every pair
of classes, every pair of algorithms) reads each comparison by its own paired t-test:
supported when every comparison's 95% interval lies on the claim's side (an
intersection-union test: its level is that of each one, 2.5%); not supported when at least
one comparison is on the other side after Holm's correction over the comparisons (one-sided
p <= 2.5% adjusted: the family-wise error stays at 2.5% under the null that every
comparison has mean zero). The shown interval is the least clear comparison's 95% one when
supported, else the most contradicting comparison's at 1 - 5%/m, m comparisons, which lies
off zero exactly when Holm's first step rejects. (The former reading, the worst comparison's
value per seed, has a mean of the wrong sign under that null and said "not supported" for
identical algorithms.)

The readings, as the paper's own tables support them; each function's docstring states its
null:

1. :func:`track_claims`: Selective's test-track l2 below SafeDAgger's (table "Mean
   l2-Norm on Unseen Test Track"), per track; one family with Holm over the tracks, the
   paired table's rule for the same comparisons (report.paired), so the tables agree.
2. :func:`all_iterations_claim`: Selective better than SafeDAgger "in all iterations" (the
   convergence figure), train-track eval l2 of iterations 1..N.
3. :func:`straight_weakness_claim`: LS and HS have the lowest weakness (table "Coefficient
   of weakness"): each of LS and HS below each turn class.
4. :func:`turn_share_claim`: the queries concentrate in the turn classes (table "Query to
   expert": 98%).
5. :func:`stress_claim` (ours): the interactive methods leave the road less than BC and
   DAgger on the unseen stress tracks.
6. :func:`premise_claim`: DAgger beats BC, the premise of the paper's introduction (a policy
   trained on expert data drifts into states the data lack, and interaction repairs this):
   a testbed where it fails cannot test a claim about DAgger's variants.
7. :func:`ensemble_claims` (ours): each gated ensemble (EnsembleDAgger, ThriftyDAgger) below
   "DAgger x5", the same five networks without a gate (algorithms.controls): what the gate
   adds beyond averaging five networks. One family, Holm over the gates that ran.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from sdagger_cli.report.declared import (
    declared_measure,
    declared_reading,
    held_to,
    preregistration_of,
)
from sdagger_cli.report.fmt import fmt_ci
from sdagger_cli.report.names import display_name, is_control
from sdagger_cli.report.paired import (
    family_verdicts,
    mean_test,
    mean_test_l2,
    paired,
    paired_values,
)
from sdagger_cli.report.read import Run, tested_tracks
from sdagger_cli.report.readings import (  # noqa: F401 (Reading, verdict: the readings' own)
    SIDE_LEVEL,
    Reading,
    any_of,
    every,
    holm_step_levels,
    single,
    verdict,
)
from sdagger_cli.report.stats import (
    NAN,
    mean_ci,
)
from sdagger_cli.report.stress import ALL, has_stress, run_value
from sdagger_cli.report.table import Table, frame
from sdagger_cli.report.testable import untestable

TURN_CLASSES = ("LL", "HL", "LR", "HR")
STRAIGHT_CLASSES = ("LS", "HS")
EVEN_TURN_SHARE = len(TURN_CLASSES) / (len(TURN_CLASSES) + len(STRAIGHT_CLASSES))
BASELINES = ("bc", "dagger")
"""The non-interactive methods of the stress claim: BC never hands over, DAgger mixes by a
fixed beta, neither asks who should drive at a state."""


def by_seed(runs: Sequence[Run], value: Callable[[Run], float]) -> dict[int, float]:
    return {run.seed: v for run in runs if math.isfinite(v := value(run))}


def paired_by_seed(ours: dict[int, float], theirs: dict[int, float]) -> list[float]:
    """ours - theirs over the seeds both have, in seed order."""
    return [ours[s] - theirs[s] for s in sorted(ours.keys() & theirs.keys())]


TRACK_VERDICTS = {"Selective lower": "supported", "Selective higher": "not supported"}
"""The paired table's words for the paper's family, as the claims table says them."""


def track_claims(selective: list[Run], safedagger: list[Run]) -> dict[str, Reading]:
    """Per test track, Selective - SafeDAgger test-track l2, paired, claimed below zero: the
    paper's family of the paired table, read by its rule (Holm over the tracks; report.paired),
    so both tables give one verdict. Null: the paired difference has mean zero on every
    track."""
    tracks = tested_tracks(selective)
    results = [paired(selective, safedagger, track) for track in tracks]
    readings = {}
    for track, result, (holm_p, words), level in zip(
            tracks, results, family_verdicts(results), holm_step_levels(results), strict=True):
        shown = f"Holm p {holm_p:.3f} over {len(tracks)} tracks" if math.isfinite(holm_p) else ""
        readings[track] = Reading(TRACK_VERDICTS.get(words, words), result.mean,
                                  mean_ci(result.differences, level)[1], result.n, shown, level)
    return readings


def iteration_differences(first: list[Run], second: list[Run], column: str = "eval_mean_l2"
                          ) -> dict[int, list[float]]:
    """Per iteration 1..N of ``first``, first - second of the rows' ``column`` (by default
    pi_i's train-track eval l2), paired by seed; iterations with no pair are left out. The
    one owner of a per-iteration paired difference: the claims, the regime table's figure
    and the report's paired_iterations figure (report.differences) read it."""
    iterations = sorted({i for run in first for i in run.iterations if i >= 1})
    return {i: d for i in iterations if (d := paired_by_seed(
        by_seed(first, lambda r, i=i: r.value(i, column)),
        by_seed(second, lambda r, i=i: r.value(i, column))))}


def all_iterations_claim(selective: list[Run], safedagger: list[Run]) -> Reading:
    """Every iteration 1..N's paired Selective - SafeDAgger eval l2 claimed below zero
    (:func:`every` over the iterations). Null: in every iteration the paired difference has
    mean zero (the two algorithms alike); "not supported" then comes out in at most 2.5% of
    studies."""
    diffs = iteration_differences(selective, safedagger)
    return every(list(diffs.values()), -1, [f"iteration {i}" for i in diffs])


def mean_weakness(run: Run) -> dict[str, float]:
    """Per turn and straight class, the mean weakness over iterations 0..N-1 (the policies
    that drive aggregation); NaN where it has none."""
    drivers = [i for i in run.iterations if i < max(run.iterations)]
    if not drivers:
        return dict.fromkeys((*TURN_CLASSES, *STRAIGHT_CLASSES), NAN)
    values = {c: [run.value(i, f"weakness_{c}") for i in drivers]
              for c in (*TURN_CLASSES, *STRAIGHT_CLASSES)}
    return {c: float(np.mean(finite)) if (finite := [x for x in v if math.isfinite(x)])
            else NAN for c, v in values.items()}


def straight_weakness_claim(selective: list[Run]) -> Reading:
    """For each straight class s (LS, HS) and turn class t (LL, HL, LR, HR), per seed the
    mean weakness of t minus that of s, claimed above zero (:func:`every` over the 8 pairs).
    Null: every pair has mean difference zero (the six classes alike); the paper's own means
    put LS (0.001) and HS (0.014) lowest, though not every one of its rows does."""
    weakness = {run.seed: mean_weakness(run) for run in selective}
    pairs = [(t, s) for s in STRAIGHT_CLASSES for t in TURN_CLASSES]
    diffs = [[w[t] - w[s] for _, w in sorted(weakness.items())
              if math.isfinite(w[t] - w[s])] for t, s in pairs]
    return every(diffs, 1, [f"{t} - {s}" for t, s in pairs])


def turn_share_margin(run: Run) -> float:
    """Share of the run's queries triggered by a turn class, minus the even 2/3."""
    turns = sum(run.total(f"queries_{c}") for c in TURN_CLASSES)
    unsafe = turns + sum(run.total(f"queries_{c}") for c in STRAIGHT_CLASSES)
    return turns / unsafe - EVEN_TURN_SHARE if unsafe > 0 else NAN


def turn_share_claim(selective: list[Run]) -> Reading:
    """Per seed, the turn classes' share of Selective's queries (by the class that triggered
    them) minus 2/3, claimed above zero. Null: the share has mean 2/3, what queries spread
    evenly over the six unsafe classes give."""
    return single(list(by_seed(selective, turn_share_margin).values()), 1)


def interactive(runs: dict[str, list[Run]]) -> list[str]:
    """The interactive methods of the stress claim: every algorithm of the tree that decides
    at each state whether the expert takes over, by a gate on the learner (SafeDAgger,
    Selective SafeDAgger, EnsembleDAgger, HG-DAgger, LazyDAgger, ThriftyDAgger): every one
    but the BASELINES and the controls (BC x5, DAgger x5: baselines with five networks)."""
    return [algo for algo in runs if algo not in BASELINES and not is_control(algo)]


def stress_offroad(runs: Sequence[Run]) -> dict[int, float]:
    """Per seed, the returned policy's off-road events per km, mean over the stress tracks
    (the stress table's 'all')."""
    return by_seed(runs, lambda run: run_value(run, ALL, "offroad_per_km"))


def stress_claim(runs: dict[str, list[Run]]) -> Reading | None:
    """For each interactive method m (:func:`interactive`) and each of BC and DAgger b
    present, per seed the off-road events per km over the stress suite of m minus b, paired
    by seed, claimed below zero (:func:`every` over the pairs). Null: every pair has mean
    difference zero (on the stress tracks no method leaves the road less than another).
    "Supported" needs every pair at 2 seeds or more: a method run at one seed leaves it
    inconclusive. None when no BC or DAgger run, or no interactive one, drove the stress suite."""
    offroad = {algo: stress_offroad(rs) for algo, rs in runs.items()}
    offroad = {algo: v for algo, v in offroad.items() if v}
    baselines = [b for b in BASELINES if b in offroad]
    methods = [m for m in interactive(runs) if m in offroad]
    if not baselines or not methods:
        return None
    pairs = [(m, b) for m in methods for b in baselines]
    return every([paired_by_seed(offroad[m], offroad[b]) for m, b in pairs], -1,
                 [f"{display_name(m)} - {display_name(b)}" for m, b in pairs])


def premise_claim(dagger: list[Run], bc: list[Run]) -> Reading:
    """DAgger - BC per seed, paired, claimed below zero on the test-track l2 or on the
    test-track off-road events per km (each the mean over the test tracks; :func:`any_of`
    over the two that the runs have, Holm within the pair). Null: both paired differences
    have mean zero (interaction repairs nothing that BC's expert data lack). The stress
    suite's off-road rate belongs to the stress claim, not to this one."""
    comparisons, labels = [], []
    for label, value in (("test-track l2", mean_test_l2),
                         ("test-track off-road/km", mean_test("offroad_per_km"))):
        d = paired_by_seed(by_seed(dagger, value), by_seed(bc, value))
        if d:
            comparisons.append(d)
            labels.append(f"DAgger - BC {label}")
    return any_of(comparisons, -1, labels)


ENSEMBLE_CONTROL = "dagger_x5"
"""The learner of the gated ensembles without their gate (algorithms.controls)."""
GATED_ENSEMBLES = ("ensembledagger", "thriftydagger")


def ensemble_claim(gate: str) -> str:
    """The claims table's words for ``gate``'s row of :func:`ensemble_claims`."""
    return (f"{display_name(gate)}'s gate adds beyond its ensemble (below "
            f"{display_name(ENSEMBLE_CONTROL)}; ours)")


def ensemble_claims(runs: dict[str, list[Run]]) -> dict[str, Reading]:
    """Per gated ensemble that ran beside :data:`ENSEMBLE_CONTROL`, its test-track l2 (mean
    over the tracks) minus the control's, paired by seed, claimed below zero: one family,
    Holm over the gates, read by the paired table's rule (report.paired.family_verdicts).
    Null: each paired difference has mean zero (the gate adds nothing to five networks)."""
    gates = [gate for gate in GATED_ENSEMBLES if gate in runs]
    if ENSEMBLE_CONTROL not in runs or not gates:
        return {}
    control = by_seed(runs[ENSEMBLE_CONTROL], mean_test_l2)
    results = [paired_values(by_seed(runs[gate], mean_test_l2), control) for gate in gates]
    names = [display_name(gate) for gate in gates]
    readings = {}
    for gate, name, result, (holm_p, words), level in zip(
            gates, names, results, family_verdicts(results, names), holm_step_levels(results),
            strict=True):
        words = {f"{name} lower": "supported", f"{name} higher": "not supported"}.get(words,
                                                                                   words)
        shown = f"Holm p {holm_p:.3f} over {len(gates)}" if math.isfinite(holm_p) else ""
        readings[gate] = Reading(words, result.mean, mean_ci(result.differences, level)[1],
                                 result.n, shown, level)
    return readings


def track_claim(track: str) -> str:
    """The claims table's words for the paper's claim on one unseen track."""
    return f"Selective's {track} l2 below SafeDAgger's"


ALL_ITERATIONS_CLAIM = ("Selective better than SafeDAgger in all iterations (train-track eval "
                        "l2)")
WEAKNESS_CLAIM = "LS and HS have the lowest weakness"
TURN_SHARE_CLAIM = "Queries concentrate in the turn classes"
PREMISE_CLAIM = "DAgger beats BC (the premise: interaction repairs what D0 lacks)"

STRESS_CLAIM = ("The interactive methods leave the road less than BC and DAgger on unseen "
                "stress tracks (ours)")


def has_claims(runs: dict[str, list[Run]]) -> bool:
    """Whether the claims table has a row to read: Selective's runs, DAgger's and BC's, a
    gated ensemble's beside DAgger x5's, or a pre-registered claim (report.declared)."""
    return ("selective" in runs or all(algo in runs for algo in BASELINES)
            or bool(ensemble_claims(runs)) or preregistration_of(runs) is not None)


def claim_rows(runs: dict[str, list[Run]]) -> list[tuple[str, str, Reading]]:
    """(claim, measure, reading) per claim (module docstring), for :func:`has_claims` runs:
    Selective's claims when it ran (those against SafeDAgger read "no SafeDAgger runs"
    without it), the premise when DAgger and BC ran, the ensemble rows beside DAgger x5,
    the stress claim when the runs drove the stress suite."""
    selective, safedagger = runs.get("selective", []), runs.get("safedagger", [])
    rows: list[tuple[str, str, Reading | str]] = []
    none = "no SafeDAgger runs"
    if selective:
        tracks = tested_tracks(selective)
        blocked = (untestable(("selective", selective), ("safedagger", safedagger))
                   if safedagger else None)

        def read(reading: Reading) -> Reading:
            return dataclasses.replace(reading, verdict=blocked) if blocked else reading

        readings = track_claims(selective, safedagger) if safedagger else {}
        for track in tracks:
            rows.append((track_claim(track), "Selective - SafeDAgger, paired",
                         read(readings[track]) if track in readings else none))
        rows.append((ALL_ITERATIONS_CLAIM, "Selective - SafeDAgger per iteration, paired",
                     read(all_iterations_claim(selective, safedagger)) if safedagger
                     else none))
        rows.append((WEAKNESS_CLAIM, "turn-class - straight-class mean weakness, per pair",
                     straight_weakness_claim(selective)))
        rows.append((TURN_SHARE_CLAIM, "turn classes' share of Selective's queries - 2/3",
                     turn_share_claim(selective)))
    if all(algo in runs for algo in BASELINES):
        rows.append((PREMISE_CLAIM, "DAgger - BC, paired, test-track l2 or off-road/km",
                     premise_claim(runs["dagger"], runs["bc"])))
    for gate, reading in ensemble_claims(runs).items():
        rows.append((ensemble_claim(gate), f"{display_name(gate)} - "
                     f"{display_name(ENSEMBLE_CONTROL)} test-track l2, paired", reading))
    if has_stress(runs) and interactive(runs):
        rows.append((STRESS_CLAIM, "interactive - BC or DAgger off-road/km, paired",
                     stress_claim(runs) or "no BC or DAgger stress runs"))
    def as_reading(reading: Reading | str) -> Reading:
        return Reading(reading, NAN, NAN, 0) if isinstance(reading, str) else reading

    rows = [(claim, measure, as_reading(reading)) for claim, measure, reading in rows]
    plan = preregistration_of(runs)
    if plan is None:
        return rows
    declared = [(claim.words, declared_measure(claim, runs),
                 as_reading(declared_reading(claim, runs)))
                for claim in plan.claims]
    return [(claim, measure, held_to(reading, plan)) for claim, measure, reading in
            declared + [(claim, f"{measure} (secondary)", reading)
                        for claim, measure, reading in rows]]


def claims_table(runs: dict[str, list[Run]]) -> Table:
    """The claims, measured (:func:`claim_rows`), as a table: each row's interval at the level
    its verdict reads (the ``level`` column), and the side it is claimed on."""
    header = ["Claim", "measured", "mean ± CI", "CI level", "seeds", "verdict"]
    csv_header = ["claim", "measure", "mean", "ci_half", "level", "claimed", "n", "verdict"]
    shown, data = [], []
    for claim, measure, reading in claim_rows(runs):
        what = f"{measure}; shown: {reading.shown}" if reading.shown else measure
        level = f"{100 * reading.level:.4g}%" if math.isfinite(reading.half) else ""
        shown.append([claim, what, fmt_ci(reading.mean, reading.half, 4), level,
                      str(reading.n), reading.verdict])
        data.append([claim, what, "" if not math.isfinite(reading.mean) else
                     f"{reading.mean:.4f}", "" if not math.isfinite(reading.half) else
                     f"{reading.half:.4f}", f"{reading.level:.4f}",
                     "below 0" if reading.side < 0 else "above 0", str(reading.n),
                     reading.verdict])
    bold = np.array([[False] * 5 + [row[-1] in ("supported", "not supported")]
                     for row in shown], dtype=bool)
    family = (" the gated ensembles against DAgger ×5 are one family, Holm over the gates;"
              if ensemble_claims(runs) else "")
    notes = ["Each claim of the paper (and ours on the stress suite) from per-seed numbers, "
             "paired by seed. supported: the data show it at the 5% level (2.5% a side); "
             "not supported: they show the opposite; inconclusive otherwise (always at one "
             "seed); untestable: the compared runs spent under 90% of their budget or are "
             "identical row for row, so no difference can be measured. Selective − "
             f"SafeDAgger per track is one family, Holm over the tracks, as in the paired "
             f"table;{family} another claim about one difference reads its 95% t-interval; a "
             "claim about every one of several comparisons (iterations, class pairs, algorithm "
             "pairs) is supported when every comparison's 95% interval is on its side and not "
             "supported when one is on the other after Holm's correction. The interval "
             "printed is the one the verdict reads, at the level in its row: 1 − 5%/k at the "
             "Holm step with k comparisons left, so a verdict implies it excludes zero. A "
             "claim read on two metrics names both in its row. The readings and their null "
             "hypotheses are in sdagger_cli/report/claims.py."]
    return Table("claims_table", "The paper's claims, measured", notes, frame(header, shown),
                 frame(csv_header, data), bold=bold)
