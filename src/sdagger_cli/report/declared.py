"""Pre-registered claims: what a study declares before any run, and how the report holds its
verdicts to it.

A study spec's ``preregistered`` block (runs.study) is written, before the first run, as
``preregistration.yaml`` into the folder the report reads (``<results>/<study>/<setting>/
<experiment>/``)::

    seeds: 10                       # the verdicts are read at seeds 0..9, never more or fewer
    claims:                         # each: one primary metric and one selection rule
      - first: selective            # first - second, paired by seed
        second: safedagger
        metric: test_l2             # test_l2 | test_offroad_per_km (mean over the test tracks)
        select: validation          # the pi_i the paper returns (runs.select)
        side: below                 # claimed below (or above) zero
        words: Selective SafeDAgger below SafeDAgger (the paper's claim)

Each declared claim is read on its one metric by its 95% paired t-interval (report.readings.
single): no multiplicity within a claim, and the declared claims are each their own hypothesis.
Every other row of the claims table is secondary. A verdict read at fewer seeds than declared
is "interim at n of N seeds", never "supported" or "not supported" (a verdict is not upgraded
by adding seeds after looking), and a comparison that cannot be made reads "untestable"
(report.testable).
"""

from __future__ import annotations

import dataclasses

from sdagger_cli.report.names import display_name
from sdagger_cli.report.paired import selected_mean
from sdagger_cli.report.read import Run
from sdagger_cli.report.readings import Reading, single
from sdagger_cli.report.testable import fill_note, untestable
from sdagger_cli.runs.records.preregistration import (
    METRICS,
    PREREGISTRATION,
    DeclaredClaim,
    Preregistration,
    read_preregistration,
)


def declared_measure(claim: DeclaredClaim, runs: dict[str, list[Run]]) -> str:
    """A declared claim's "measured" words in the claims table, with the share of each side's
    labels a budget-matched fill supplied where it is large (report.testable.fill_note)."""
    sides = [(algo, runs.get(algo, [])) for algo in (claim.first, claim.second)]
    return (f"{display_name(claim.first)} - {display_name(claim.second)} {claim.metric}, "
            f"paired, pi_i by {claim.select} (pre-registered primary){fill_note(sides)}")



def preregistration_of(runs: dict[str, list[Run]]) -> Preregistration | None:
    """The declaration in the folder the runs were found in (RunDir.results), if any."""
    for found in runs.values():
        for run in found:
            path = run.run_dir.results / PREREGISTRATION
            return (read_preregistration(path)
                    if path.is_file() else None)
    return None


def declared_reading(claim: DeclaredClaim, runs: dict[str, list[Run]]) -> Reading | str:
    """A declared claim's reading on its one metric, or the words for runs it lacks."""
    missing = [algo for algo in (claim.first, claim.second) if not runs.get(algo)]
    if missing:
        return f"no {display_name(missing[0])} runs"
    value = selected_mean(claim.select, METRICS[claim.metric])
    ours = {run.seed: value(run) for run in runs[claim.first]}
    theirs = {run.seed: value(run) for run in runs[claim.second]}
    differences = [ours[s] - theirs[s] for s in sorted(ours.keys() & theirs.keys())]
    reading = single(differences, claim.side)
    blocked = untestable((claim.first, runs[claim.first]), (claim.second, runs[claim.second]))
    return dataclasses.replace(reading, verdict=blocked) if blocked else reading


def held_to(reading: Reading, plan: Preregistration) -> Reading:
    """A reading under a declaration: at fewer seeds than declared, "interim at n of N seeds"
    in place of any verdict but untestable (module docstring)."""
    decided = reading.verdict in ("supported", "not supported")
    if not (decided or reading.verdict.startswith("inconclusive")) or reading.n >= plan.seeds:
        return reading
    return dataclasses.replace(reading, verdict=f"interim at {reading.n} of {plan.seeds} seeds")
