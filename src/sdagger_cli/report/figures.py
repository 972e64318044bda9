"""The report's figures, each a matplotlib Figure of the runs (no pyplot state).

- :func:`per_class_l2_figure`: the paper's per-class l2 per iteration (Selective SafeDAgger);
- :func:`convergence_figure`: its mean l2 over the evaluation samples per iteration, every
  algorithm, mean and 95% t-interval over seeds;
- :func:`queries_per_class_figure`: stacked bars of the labels per class per iteration
  (Selective SafeDAgger by predicted and by true class);
- :func:`unsafe_map_figure`: its Fig. 3 "Convergence rate of the proposed model": the states
  pi_i reaches on the train track, unsafe in red;
- :func:`detector_auroc_figure` (the paper has none): the unsafe detector's AUROC per
  iteration, mean and 95% t-interval over seeds;
- :func:`closed_loop_figure` (the paper has none): off-road events per km and mean |lateral
  offset| of each algorithm's returned policy on each test track, with 95% intervals.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.report.fmt import fmt_count, fmt_float
from sdagger_cli.report.names import display_name, gates_on_class_head
from sdagger_cli.report.read import Run, mean_over_seeds, read_eval_states
from sdagger_cli.report.stats import NAN, mean, mean_ci
from sdagger_cli.sim.track import Track
from sdagger_cli.sim.track_file import load_track

CLASS_COLORS = {
    "safe": "#bcbd22", "LL": "#1f77b4", "HL": "#17becf", "LR": "#d62728", "HR": "#ff9896",
    "LS": "#7f7f7f", "HS": "#2ca02c",
}
# The closed-loop evaluation states of ``unsafe_map``: truly safe, truly unsafe.
SAFE_STATE_COLOR = "#1f77b4"
UNSAFE_STATE_COLOR = "#d62728"
ALLOWABLE_L2 = 1.0
"""The paper's allowable threshold: classes with mean l2 below 1 are allowable."""


def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def per_class_l2_figure(runs: dict[str, list[Run]]) -> Figure:
    """The paper's figure "(a) Performance of the Selective SafeDAgger for all classes".

    Each unsafe-class line is the mean l2 over all validation samples of that maneuver class
    (safe and unsafe); the 'safe' line is the mean over the truly safe samples.
    """
    selective = runs["selective"]
    iterations = sorted({i for run in selective for i in run.iterations})
    fig = _figure(6.4, 4.4)
    ax = fig.subplots()
    for name in CLASS_NAMES:
        stats = [mean_ci(run.value(i, f"val_l2_{name}") for run in selective)
                 for i in iterations]
        values = [m for m, _, _ in stats]
        if any(math.isfinite(v) for v in values):
            label = "safe (truly safe samples)" if name == "safe" else name
            color = CLASS_COLORS[name]
            ax.plot(iterations, values, marker="o", color=color, label=label)
            _band(ax, iterations, stats, color)
    ax.axhline(ALLOWABLE_L2, color="black", linestyle="--", linewidth=1,
               label="allowable threshold (l2 = 1)")
    ax.set_xlabel("iteration (policy π_i)")
    ax.set_ylabel("mean l2 over all validation samples\nof the maneuver class (safe and unsafe)")
    ax.set_title("Selective SafeDAgger: l2 per maneuver class"
                 + (f" (mean and 95% CI of {len(selective)} seeds)" if len(selective) > 1
                    else ""))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", ncols=2)
    return fig


def _band(ax, iterations, stats, color, floor: float = 0.0) -> None:
    """The 95% t-interval over seeds around a line of (mean, half-width, n) per iteration,
    where any half-width is defined (two or more seeds); clipped at ``floor`` (0: neither an
    l2 nor an AUROC is ever negative)."""
    if any(math.isfinite(s[1]) for s in stats):
        low = [max(floor, m - (h if math.isfinite(h) else 0.0)) for m, h, _ in stats]
        high = [m + (h if math.isfinite(h) else 0.0) for m, h, _ in stats]
        ax.fill_between(iterations, low, high, color=color, alpha=0.2, linewidth=0)


def _per_iteration_lines(ax, runs: dict[str, list[Run]], column: str, floor: float,
                         only: Sequence[str] | None = None) -> bool:
    """One line per algorithm (of ``only``, if given; its colour by its place in ``runs``) of
    ``column``'s mean over seeds per iteration, with its 95% t-interval band; a column with
    one iteration only (BC's l2) is a dotted level. False when no algorithm has a finite value
    of ``column``."""
    drawn = False
    for index, (algo, algo_runs) in enumerate(runs.items()):
        if only is not None and algo not in only:
            continue
        iterations = sorted({i for run in algo_runs for i in run.iterations
                             if math.isfinite(run.value(i, column))})
        if not iterations:
            continue
        drawn = True
        stats = [mean_ci(run.value(i, column) for run in algo_runs) for i in iterations]
        means = [s[0] for s in stats]
        color = f"C{index}"
        label = display_name(algo) + (f" (n={len(algo_runs)})" if len(algo_runs) > 1 else "")
        if len(iterations) == 1:
            ax.axhline(means[0], color=color, linestyle=":", label=label + ", no interaction")
            continue
        ax.plot(iterations, means, marker="o", color=color, label=label)
        _band(ax, iterations, stats, color, floor)
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    return drawn


def convergence_figure(runs: dict[str, list[Run]]) -> Figure:
    """The paper's figure "(b) l2-Norm ... over 10000 samples at each iteration", all algos."""
    fig = _figure(6.4, 4.0)
    ax = fig.subplots()
    _per_iteration_lines(ax, runs, "eval_mean_l2", floor=0.0)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("mean l2 over the evaluation samples")
    ax.set_title("Convergence on the train track (mean and 95% CI over seeds)")
    ax.legend(fontsize="small")
    return fig


def has_detector(runs: dict[str, list[Run]]) -> bool:
    """Whether any run has a detector AUROC (the policy's unsafe head) in its rows."""
    return any(math.isfinite(run.value(i, "detector_auroc"))
               for rs in runs.values() for run in rs for i in run.iterations)


def detector_auroc_figure(runs: dict[str, list[Run]]) -> Figure:
    """The unsafe detector's AUROC per iteration (the paper has none): how well each policy's
    unsafe head ranks truly unsafe states above safe ones on pi_i's evaluation drive; mean and
    95% t-interval over seeds, chance at 0.5. Left the algorithms that gate on it, right the
    others."""
    fig = _figure(11.0, 4.0)
    panels = fig.subplots(1, 2, sharey=True)
    for ax, gated in zip(panels, (True, False), strict=True):
        chosen = [algo for algo in runs if gates_on_class_head(algo) == gated]
        _per_iteration_lines(ax, runs, "detector_auroc", floor=0.0, only=chosen)
        ax.axhline(0.5, color="black", linewidth=0.8, linestyle="--", label="chance")
        ax.set_ylim(0.0, 1.0)
        ax.set_title("gates its queries on it" if gated else "measured, not used to query")
        ax.legend(fontsize="small", loc="lower center", ncol=2)
    panels[0].set_ylabel("unsafe detector AUROC")
    fig.suptitle("The unsafe detector per iteration (mean and 95% CI over seeds)")
    return fig


def _query_panels(algo: str, algo_runs: Sequence[Run]) -> list[tuple[str, str]]:
    """(column prefix, caption) of each queries_per_class panel of one algorithm.

    Selective SafeDAgger gets the class its classifier predicted and the true class; the
    others the true class, from ``queries_<class>`` in runs older than ``queries_true_*``
    (for them the two are the same).
    """
    has_true = any(math.isfinite(run.total(f"queries_true_{c}"))
                   for run in algo_runs for c in CLASS_NAMES)
    true_panel = ("queries_true_" if has_true else "queries_", "by true class")
    if algo == "selective":
        predicted = ("queries_", "by predicted class (what triggered the query)")
        return [predicted, true_panel] if has_true else [predicted]
    return [true_panel]


def queried(algo_runs: Sequence[Run]) -> bool:
    """Whether any of the runs added a label."""
    return any(run.total("queries") > 0 for run in algo_runs)


def queries_per_class_figure(runs: dict[str, list[Run]]) -> Figure:
    """Stacked bars of the labels added per class per iteration (table "Query to expert")."""
    panels = [(algo, prefix, caption) for algo in runs if queried(runs[algo])
              for prefix, caption in _query_panels(algo, runs[algo])]
    fig = _figure(6.4, 1.0 + 1.9 * len(panels))
    axes = fig.subplots(len(panels), 1, squeeze=False, sharex=True)[:, 0]
    for ax, (algo, prefix, caption) in zip(axes, panels, strict=True):
        algo_runs = runs[algo]
        means = mean_over_seeds(algo_runs, [f"{prefix}{name}" for name in CLASS_NAMES])
        means = means[means.index >= 1]
        iterations = list(means.index)
        bottom = np.zeros(len(iterations))
        for name in CLASS_NAMES:
            values = np.nan_to_num(means[f"{prefix}{name}"].to_numpy(float), nan=0.0)
            ax.bar(iterations, values.tolist(), bottom=bottom.tolist(),
                   color=CLASS_COLORS[name], label=name)
            bottom = bottom + values
        total = mean(run.total("queries") for run in algo_runs)
        ax.set_title(f"{display_name(algo)}: {fmt_count(total)} queries, {caption}",
                     fontsize="medium")
        ax.set_ylabel("queries")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize="small", ncols=7, loc="lower left", bbox_to_anchor=(0, 1.2))
    axes[-1].set_xlabel("iteration")
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def unsafe_map_iterations(run: Run) -> list[int]:
    """Of iterations 1, N//2 and N (N: the run's last), those with closed-loop states."""
    last = run.final_iteration
    return [i for i in sorted({1, last // 2, last})
            if i <= last and run.run_dir.eval_states(i).is_file()]


def _draw_road(ax, track: Track) -> None:
    """The road's two edges in grey, in world coordinates [m]."""
    poses = track.sample(1.0)
    poses = np.vstack([poses, poses[:1]])
    normal = np.column_stack([-np.sin(poses[:, 2]), np.cos(poses[:, 2])]) * track.width / 2
    for side in (1.0, -1.0):
        edge = poses[:, :2] + side * normal
        ax.plot(edge[:, 0], edge[:, 1], color="0.6", linewidth=0.8)


def unsafe_map_figure(runs: dict[str, list[Run]]) -> Figure:
    """The paper's Fig. 3, "Convergence rate of the proposed model", for every algorithm.

    One row per algorithm (its first seed), panels pi_1, pi_{N//2} and pi_N: the states pi_i
    reaches driving alone on the train track in its closed-loop evaluation, red where truly
    unsafe (scaled l2 > tau_safe).
    """
    track = load_track("train")
    shown = [(algo, rs[0], unsafe_map_iterations(rs[0])) for algo, rs in runs.items()]
    shown = [item for item in shown if item[2]]
    columns = max(len(iterations) for _, _, iterations in shown)
    fig = _figure(3.0 * columns + 0.6, 0.8 + 2.7 * len(shown))
    axes = fig.subplots(len(shown), columns, squeeze=False)
    for row_axes, (algo, run, iterations) in zip(axes, shown, strict=True):
        for ax in row_axes[len(iterations):]:
            ax.set_axis_off()
        for ax, iteration in zip(row_axes, iterations, strict=False):
            positions, unsafe = read_eval_states(run.run_dir.eval_states(iteration))
            _draw_road(ax, track)
            ax.scatter(*positions[~unsafe].T, s=1.5, color=SAFE_STATE_COLOR, linewidths=0,
                       label="safe", rasterized=True)
            ax.scatter(*positions[unsafe].T, s=3, color=UNSAFE_STATE_COLOR, linewidths=0,
                       label="unsafe", rasterized=True)
            share = float(unsafe.mean()) if unsafe.size else NAN
            ax.set_title(f"$\\pi_{{{iteration}}}$: {fmt_float(100 * share, 1)}% unsafe",
                         fontsize="medium")
            ax.set_aspect("equal")
            ax.tick_params(labelsize="small")
        ax = row_axes[0]
        seeds = len(runs[algo])
        ax.set_ylabel(display_name(algo)
                      + (f"\nseed {run.seed}, first of {seeds}" if seeds > 1 else "")
                      + "\ny [m]")
    for ax in axes[-1]:
        ax.set_xlabel("x [m]")
    several = any(len(rs) > 1 for rs in runs.values())
    fig.suptitle("Convergence (paper Fig. 3): the states $\\pi_i$ reaches driving alone\n"
                 "on the train track, red where unsafe (scaled $\\ell_2 > \\tau_{safe}$)"
                 + ("; first seed only" if several else ""), fontsize="medium")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncols=2,
               fontsize="small", markerscale=6)
    return fig


def grouped_bars(ax, tracks: Sequence[str], series: dict[str, list[tuple[float, float]]],
                 ylabel: str) -> None:
    """Bars of (mean, 95% half-width) per algorithm (``series``: algo -> one per track),
    grouped by track; error bars where any half-width is defined (two or more seeds)."""
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(tracks))
    for i, (algo, stats) in enumerate(series.items()):
        heights = [mu if math.isfinite(mu) else 0.0 for mu, _ in stats]
        errors = [h if math.isfinite(h) else 0.0 for _, h in stats]
        ax.bar(x + (i - (len(series) - 1) / 2) * width, heights, width,
               yerr=errors if any(errors) else None, capsize=2, label=display_name(algo))
    ax.set_xticks(x, tracks)
    ax.set_ylabel(ylabel)


CLOSED_LOOP = (("offroad_per_km", "off-road events per km"),
               ("mean_abs_lateral_m", "mean |lateral offset| (m)"))


def closed_loop_figure(runs: dict[str, list[Run]]) -> Figure:
    """Off-road events per km and mean |lateral offset| of the returned policy on each test
    track (the summary's ``test``), every algorithm, mean and 95% t-interval over seeds."""
    tracks = sorted({t for rs in runs.values() for run in rs for t in run.summary.get("test")
                     or {}})
    fig = Figure(figsize=(max(6.0, 1.6 * len(tracks) + 2), 6.4), layout="constrained")
    axes = fig.subplots(len(CLOSED_LOOP), 1)
    for ax, (key, label) in zip(axes, CLOSED_LOOP, strict=True):
        series = {algo: [mean_ci(float(((run.summary.get("test") or {}).get(track) or {})
                                       .get(key, NAN)) for run in algo_runs)[:2]
                         for track in tracks]
                  for algo, algo_runs in runs.items()}
        grouped_bars(ax, tracks, series, label)
        ax.grid(axis="y", alpha=0.3)
        if not any(mu > 0 for stats in series.values() for mu, _ in stats):
            ax.set_ylim(0, 1)  # all zero: say so rather than draw an empty axis about 0
            ax.text(0.5, 0.5, "none on any track", transform=ax.transAxes, ha="center")
        else:
            ax.set_ylim(bottom=0)
    fig.suptitle("Unseen test tracks: the returned policy driving alone\n"
                 "(mean and 95% CI over seeds)", fontsize="medium")
    axes[0].legend(fontsize=8, ncols=2)
    return fig
