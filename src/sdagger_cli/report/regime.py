"""The protocol-3 regime table: does DAgger beat BC, per DAgger setting and selection rule?

A *cell* is one results folder made with one DAgger setting (a beta schedule, a retraining),
holding ``dagger`` and, where it was run there, ``bc``; a cell without BC takes the runs of
the ``bc`` cell given (BC has no beta, so its runs are the same whichever cell asks: the same
seed, config and shared start). Selection costs no rerun: every run of protocol 3 tests the
pi_i of each rule of runs.select (the summary's ``selections``), so each cell is read under
each rule, BC under the same rule.

Per (cell, rule), over the seeds both algorithms finished, paired by seed: the test-track l2
(mean over the test tracks) of each, DAgger - BC with its 95% interval and the seeds where
DAgger is lower, DAgger - BC in test-track off-road events per km, and the l2's speed part of
each (labels.scaled_parts: the failure BC's copying makes). The verdict is the premise claim's
rule (report.claims.any_of over the l2 and the off-road rate, Holm within the pair): it reads
one cell alone. Choosing the best of several cells on the same seeds is exploratory; the
chosen setting is confirmed on seeds of its own (docs/archive/protocol-3.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from sdagger_cli.report.claims import any_of, by_seed, iteration_differences, paired_by_seed
from sdagger_cli.report.fmt import fmt_ci
from sdagger_cli.report.paired import selected_mean
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import mean_ci
from sdagger_cli.runs.records import SELECTIONS

RULES = SELECTIONS


def cell_rows(cells: Mapping[str, Mapping[str, list[Run]]], bc_cell: str) -> list[dict]:
    """One row per (cell, rule): see the module docstring. ``cells``: name -> algo -> runs;
    a cell without ``bc`` takes ``cells[bc_cell]['bc']``."""
    rows = []
    bc_runs = cells[bc_cell].get("bc", [])
    for name, runs in cells.items():
        dagger, bc = runs.get("dagger", []), runs.get("bc") or bc_runs
        for rule in RULES:
            l2 = selected_mean(rule, "mean_l2")
            d_l2 = paired_by_seed(by_seed(dagger, l2), by_seed(bc, l2))
            offroad = selected_mean(rule, "offroad_per_km")
            d_off = paired_by_seed(by_seed(dagger, offroad), by_seed(bc, offroad))
            speed = selected_mean(rule, "l2_speed")
            reading = any_of([d for d in (d_l2, d_off) if d], -1,
                             [lab for lab, d in (("l2", d_l2), ("off-road/km", d_off)) if d])
            rows.append({
                "cell": name, "rule": rule, "seeds": len(d_l2),
                "bc_l2": mean_ci(by_seed(bc, l2).values()),
                "dagger_l2": mean_ci(by_seed(dagger, l2).values()),
                "difference_l2": mean_ci(d_l2),
                "dagger_lower": sum(d < 0 for d in d_l2),
                "difference_offroad": mean_ci(d_off),
                "bc_speed_part": mean_ci(by_seed(bc, speed).values()),
                "dagger_speed_part": mean_ci(by_seed(dagger, speed).values()),
                "verdict": reading.verdict,
            })
    return rows


HEADER = ("| cell | select | seeds | BC l2 | DAgger l2 | DAgger − BC l2 | DAgger lower | "
          "DAgger − BC off-road/km | speed part BC | speed part DAgger | DAgger beats BC |")


def regime_markdown(rows: list[dict]) -> str:
    """:func:`cell_rows` as a markdown table (test tracks, means ± 95% t-intervals)."""
    lines = [HEADER, "|" + "---|" * HEADER.count(" | ") + "---|"]
    for row in rows:
        def ci(key: str, row: dict = row) -> str:
            return fmt_ci(*row[key][:2], 3)
        lines.append(
            f"| {row['cell']} | {row['rule']} | {row['seeds']} | {ci('bc_l2')} | "
            f"{ci('dagger_l2')} | {ci('difference_l2')} | {row['dagger_lower']} of "
            f"{row['seeds']} | {ci('difference_offroad')} | {ci('bc_speed_part')} | "
            f"{ci('dagger_speed_part')} | {row['verdict']} |")
    return "\n".join(lines) + "\n"


def regime_figure(cells: Mapping[str, Mapping[str, list[Run]]], bc_cell: str,
                  stem: Path) -> list[Path]:
    """Per cell, DAgger - BC of the train-track eval l2 per iteration 1..N (claims.
    iteration_differences; figures drawn before it also showed iteration 0), mean and 95%
    band over seeds; written as ``stem``.png and .pdf (report.build.save_figure)."""
    from matplotlib.figure import Figure

    from sdagger_cli.report.build import save_figure

    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.subplots()
    for name, runs in cells.items():
        bc = runs.get("bc") or cells[bc_cell].get("bc", [])
        diffs = iteration_differences(runs.get("dagger", []), bc)
        xs = sorted(diffs)
        stats = [mean_ci(diffs[i]) for i in xs]
        means = np.array([m for m, _, _ in stats])
        halves = np.nan_to_num(np.array([h for _, h, _ in stats]))
        (line,) = ax.plot(xs, means, marker="o", ms=3, label=name)
        ax.fill_between(xs, means - halves, means + halves, color=line.get_color(), alpha=0.15)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel("iteration i")
    ax.set_ylabel("DAgger − BC, train-track eval l2")
    ax.legend(fontsize=8)
    stem.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, stem)
