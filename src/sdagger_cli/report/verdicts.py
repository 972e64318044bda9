"""The README's ``verdicts`` block: every claim of the claims table (report.claims) in plain
words, a few lines per results folder, so that the first screen states each regime's verdicts
from the records. The numbers and rules are the claims table's; this only groups
and words them:

- the paper's claim: Selective SafeDAgger below SafeDAgger, per unseen track;
- the premise: DAgger beats BC (without it no claim about DAgger's variants is testable);
- the gates beyond five networks: each gated ensemble below DAgger ×5 (where the controls ran);
- the other claims: all iterations, the weakness order, the query share, the stress suite.

Each reading is its verdict, then the claims table's shown comparison: its mean ± the
half-width of its interval (95%; for a claim over m comparisons the one the claims table
shows, at 1 - 5%/m), 3 decimals, in that comparison's unit (the claims table's "measured"
column: l2 for the track claims and the premise, off-road events per km for the stress claim,
a share or a weakness difference for the query and weakness claims).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sdagger_cli.report.claims import (
    ALL_ITERATIONS_CLAIM,
    GATED_ENSEMBLES,
    PREMISE_CLAIM,
    STRESS_CLAIM,
    TURN_SHARE_CLAIM,
    WEAKNESS_CLAIM,
    Reading,
    claim_rows,
    ensemble_claim,
    has_claims,
    track_claim,
)
from sdagger_cli.report.fmt import fmt_ci
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run, tested_tracks
from sdagger_cli.report.table import Table

OTHER_CLAIMS = {ALL_ITERATIONS_CLAIM: "better in all iterations",
                WEAKNESS_CLAIM: "LS and HS the least weak classes",
                TURN_SHARE_CLAIM: "queries in the turn classes",
                STRESS_CLAIM: "the interactive methods off the road less (ours)"}
"""The short words of the claims the last line groups."""


def said(reading: Reading) -> str:
    """'verdict (mean ± half)', or the verdict alone where there is no number."""
    if not math.isfinite(reading.mean):
        return reading.verdict
    return f"{reading.verdict} ({fmt_ci(reading.mean, reading.half, 3)})"


def regime(runs: dict[str, list[Run]], folder: str) -> str:
    """The regime in words, from the runs' configs (:attr:`Run.config`): their D0
    (noise-injected where ``data.steering_noise`` or ``data.speed_noise`` is set, the paper's
    clean D0 where neither is; "mixed" if the runs differ), their protocol version (one per
    report, report.read.check_alike) and folder. The preset's name is left out: a record keeps
    the name it ran under, and one preset's name can stand for different protocol versions."""
    configs = [run.config for found in runs.values() for run in found]
    if not configs:
        return f"No runs (`{folder}/`)"
    noisy = {any(config.get("data", {}).get(key) for key in ("steering_noise", "speed_noise"))
             for config in configs}
    d0 = {frozenset({True}): "Noise-injected D0", frozenset({False}): "The paper's clean D0"}.get(
        frozenset(noisy), "Mixed D0 (noise-injected and clean)")
    return f"{d0} (protocol {configs[0].get('protocol_version', 1)}, `{folder}/`)"


def verdicts_block(runs: dict[str, list[Run]], folder: str,
                   tables: Mapping[str, Table] | None = None) -> str:
    """The block's body (module docstring): a heading line, then one line per group of
    claims that the runs measure. ``tables`` is unused (the claims are re-read from the runs,
    as the claims table reads them)."""
    if not any(runs.values()) or not has_claims(runs):
        return f"{regime(runs, folder)}: no claim is measured by these runs.\n"
    readings = {claim: reading for claim, _, reading in claim_rows(runs)}
    bullets = []
    tracks = tested_tracks(runs.get("selective", []))
    if tracks:
        bullets.append("the paper's claim (Selective SafeDAgger below SafeDAgger): " + "; ".join(
            f"{track} {said(readings[track_claim(track)])}" for track in tracks))
    if PREMISE_CLAIM in readings:
        bullets.append(f"the premise (DAgger beats BC): {said(readings[PREMISE_CLAIM])}")
    gates = [gate for gate in GATED_ENSEMBLES if ensemble_claim(gate) in readings]
    if gates:
        bullets.append("the gate beyond five networks (below DAgger ×5): " + "; ".join(
            f"{display_name(gate)} {said(readings[ensemble_claim(gate)])}" for gate in gates))
    others = [f"{words} {said(readings[claim])}" for claim, words in OTHER_CLAIMS.items()
              if claim in readings]
    if others:
        bullets.append("the other claims: " + "; ".join(others))
    lines = [f"**{regime(runs, folder)}**:"] + [
        f"- {bullet}{'.' if k == len(bullets) - 1 else ';'}" for k, bullet in enumerate(bullets)]
    return "\n".join(lines) + "\n"
