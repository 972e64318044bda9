"""The stress suite (ours, beyond the paper): how safely each algorithm's returned policy drives
on unseen tracks harder than the training track (``loop.stress_tracks``, tracks/README.md).

- :func:`stress_table`: per algorithm and stress track, and over all of them, the mean l2,
  off-road events per km, mean |lateral offset| and the share of full laps, each as mean ±
  half-width of the 95% t-interval over seeds;
- :func:`stress_figure`: off-road events per km by algorithm and track.

"All" is, per seed, the mean over the stress tracks, then the interval over seeds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from sdagger_cli.report.figures import grouped_bars
from sdagger_cli.report.fmt import fmt_ci, fmt_ci_n, fmt_float
from sdagger_cli.report.names import display_name
from sdagger_cli.report.read import Run
from sdagger_cli.report.stats import NAN, best, mean, mean_ci
from sdagger_cli.report.table import Table, frame

METRICS = (("mean_l2", "mean l2", 3), ("offroad_per_km", "off-road / km", 2),
           ("mean_abs_lateral_m", "abs lateral (m)", 3), ("full_lap_share", "full laps", 2))
ALL = "all"


def stress_tracks(runs: dict[str, list[Run]]) -> list[str]:
    """The stress tracks of any run, in the order the runs list them."""
    seen: dict[str, None] = {}
    for algo_runs in runs.values():
        for run in algo_runs:
            seen.update(dict.fromkeys(run.summary.get("stress") or {}))
    return list(seen)


def has_stress(runs: dict[str, list[Run]]) -> bool:
    return bool(stress_tracks(runs))


def run_value(run: Run, track: str, key: str) -> float:
    """One run's figure on a track; for ALL, its mean over the stress tracks it drove."""
    stress = run.summary.get("stress") or {}
    if track == ALL:
        return mean(run_value(run, t, key) for t in stress)
    value = (stress.get(track) or {}).get(key)
    return NAN if value is None else float(value)


def _stats(algo_runs: Sequence[Run], track: str, key: str) -> tuple[float, float, int]:
    return mean_ci(run_value(run, track, key) for run in algo_runs)


def stress_table(runs: dict[str, list[Run]]) -> Table:
    tracks = [*stress_tracks(runs), ALL]
    algos = [algo for algo in runs if any(run.summary.get("stress") for run in runs[algo])]
    header = ["Track", "Algorithm", *(label for _, label, _ in METRICS), "n"]
    csv_header = ["track", "algo"]
    for key, _, _ in METRICS:
        csv_header += [f"{key}_mean", f"{key}_ci95", f"{key}_n"]
    shown, data, bold, rules = [], [], [], set()
    for track in tracks:
        rules.add(len(shown))
        stats = {algo: [_stats(runs[algo], track, key) for key, _, _ in METRICS]
                 for algo in algos}
        # lowest l2, off-road and |lateral|; highest full-lap share; per metric, by algorithm
        wins = [best([stats[a][m][0] for a in algos], [stats[a][m][2] for a in algos],
                     lower=key != "full_lap_share") for m, (key, _, _) in enumerate(METRICS)]
        for i, algo in enumerate(algos):
            cells = stats[algo]
            n = max(k for _, _, k in cells)  # a metric with fewer seeds says so in its cell
            shown.append([track if i == 0 else "", display_name(algo),
                          *(fmt_ci(mu, h, digits) if k == n else fmt_ci_n(mu, h, k, digits)
                            for (mu, h, k), (_, _, digits) in zip(cells, METRICS, strict=True)),
                          str(n)])
            bold.append([False, False, *(win[i] for win in wins), False])
            row = [track, algo]
            for (mu, half, n), (_, _, digits) in zip(cells, METRICS, strict=True):
                row += [fmt_float(mu, digits + 1), fmt_float(half, digits + 1), str(n)]
            data.append(row)
    seeds = sorted({len(rs) for rs in runs.values()})
    notes = [
        "Ours, beyond the paper: the returned policy (best pi_i on the validation set) drives "
        "alone on each unseen stress track (loop.stress_tracks, loop.stress_samples steps). "
        "Mean ± half-width of the 95% t-interval over the row's n seeds (the mean alone for "
        "one seed); best in bold among the algorithms with the most seeds (lowest l2, "
        "off-road/km and abs lateral offset, highest share of full laps; never a one-seed "
        "mean, none when all are equal; stats.best). "
        "Full laps: clean laps / (clean laps + off-road events), a lap attempt ending either "
        "as a whole lap on the road or off it. 'all': per seed the mean over the stress "
        "tracks.",
        f"Seeds per algorithm: {', '.join(map(str, seeds))}.",
    ]
    mask = np.array(bold, bool) if bold else None
    return Table("stress_table", "Safety on the unseen stress tracks", notes,
                 frame(header, shown), frame(csv_header, data), bold=mask,
                 rules=rules - {0})


def stress_figure(runs: dict[str, list[Run]]) -> Figure:
    """Grouped bars: off-road events per km of each algorithm on each stress track, with the
    95% t-interval over seeds as error bars (none for one seed)."""
    tracks = stress_tracks(runs)
    algos = [algo for algo in runs if any(run.summary.get("stress") for run in runs[algo])]
    fig = Figure(figsize=(max(6.0, 1.4 * len(tracks) + 2), 3.8), layout="constrained")
    ax = fig.add_subplot()
    series = {algo: [_stats(runs[algo], track, "offroad_per_km")[:2] for track in tracks]
              for algo in algos}
    grouped_bars(ax, tracks, series, "off-road events per km")
    ax.set_title("Unseen stress tracks: off-road events per km (lower is safer)")
    ax.legend(fontsize=8)
    return fig
