"""The regime study: BC against DAgger under the paper's protocol, per D0 setting.

Each setting is a results folder of `sdagger compare experiment=paper --algos bc,dagger`
with that setting's overrides. Per setting and algorithm: the returned policy's test-track
l2 (mean over the test tracks) and its off-road events per km over the stress suite, each a
mean with its 95% t-interval over seeds; then DAgger - BC paired by seed, and the premise
claim's verdict (report.claims.premise_claim: Holm over the two measures). Writes a
markdown table to stdout and, with --figure, the `regime` figure (png and pdf).

With ``--gated NAME=FOLDER ...`` (a setting and detector each, e.g. ``off/own_drive=...``), a
second table: per folder and algorithm (the paper's five, those found), its seeds, test-track l2,
stress off-road/km, expert labels of the budget, capped iterations per seed, and the detector
AUROC on pi_i's own evaluation drive (iterations.csv's ``detector_auroc``, states that never
trained it), the mean over iterations 0..N per seed, then mean ± 95% t-interval over seeds;
with --figure also ``<stem>_auroc``: that AUROC per iteration, mean over seeds.

    PYTHONPATH=src .venv/bin/python scripts/regime_study.py \
        off=results/regime/off/paper "off, body feedback=results/regime/off_body/paper" \
        "off, wheel input=results/regime/off_wheel/paper" small=results/regime/small/paper \
        today=results/v1/paper --figure docs/figures/regime \
        --gated off/holdout=results/regime/off/paper \
                off/own_drive=results/regime/off_own_drive/paper \
                today/holdout=results/regime/today/paper \
                today/own_drive=results/regime/today_own_drive/paper
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import yaml

from sdagger_cli.report.claims import by_seed, mean_test_l2, paired_by_seed, premise_claim
from sdagger_cli.report.fmt import fmt_ci
from sdagger_cli.report.read import discover_runs
from sdagger_cli.report.stats import mean_ci
from sdagger_cli.report.stress import ALL, run_value

ALGOS = ("bc", "dagger")
NAMES = {"bc": "BC", "dagger": "DAgger"}
GATED_ORDER = ("bc", "dagger", "ensembledagger", "safedagger", "selective")
MEASURES = {
    "test-track l2": mean_test_l2,
    "stress off-road/km": lambda run: run_value(run, ALL, "offroad_per_km"),
}


def settings(pairs: list[str]) -> dict[str, dict]:
    out = {}
    for pair in pairs:
        name, _, folder = pair.partition("=")
        runs, _ = discover_runs(Path(folder))
        out[name] = {algo: runs.get(algo, []) for algo in ALGOS}
        out[name]["folder"] = folder
    return out


def table(study: dict[str, dict]) -> str:
    head = ["setting", "folder", "seeds", *(f"{a} {m}" for m in MEASURES for a in ("BC", "DAgger")),
            *(f"DAgger - BC {m}" for m in MEASURES), "DAgger beats BC"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, runs in study.items():
        cells = [name, f"`{runs['folder']}`"]
        seeds = sorted({r.seed for r in runs["bc"]} & {r.seed for r in runs["dagger"]})
        cells.append(f"{len(seeds)} ({', '.join(map(str, seeds))})")
        for value in MEASURES.values():
            for algo in ALGOS:
                values = list(by_seed(runs[algo], value).values())
                cells.append(fmt_ci(*mean_ci(values)[:2], 3))
        for value in MEASURES.values():
            d = paired_by_seed(by_seed(runs["dagger"], value), by_seed(runs["bc"], value))
            cells.append(fmt_ci(*mean_ci(d)[:2], 3))
        cells.append(premise_claim(runs["dagger"], runs["bc"]).verdict)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def save(fig, title: str, stem: Path) -> None:
    """The figure, titled, as ``stem``.png and .pdf."""
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    stem.parent.mkdir(parents=True, exist_ok=True)
    for suffix in (".png", ".pdf"):
        fig.savefig(stem.with_suffix(suffix), dpi=120)
    plt.close(fig)


def figure(study: dict[str, dict], stem: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MEASURES), figsize=(9, 3.4))
    names = list(study)
    for ax, (measure, value) in zip(axes, MEASURES.items(), strict=True):
        if measure == "test-track l2":
            ax.set_yscale("log")  # the unperturbed D0's l2 is 4-15x the others'
        for k, algo in enumerate(ALGOS):
            for j, name in enumerate(names):
                values = list(by_seed(study[name][algo], value).values())
                mean, half, _ = mean_ci(values)
                x = j + (k - 0.5) * 0.3
                ax.scatter([x] * len(values), values, s=12, alpha=0.5,
                           color=f"C{k}", label=None)
                low = min(half, 0.999 * mean) if ax.get_yscale() == "log" else half
                ax.errorbar([x], [mean], yerr=[[0 if math.isnan(half) else low],
                                               [0 if math.isnan(half) else half]], fmt="o",
                            color=f"C{k}", capsize=4, label=NAMES[algo] if j == 0 else None)
        ax.set_xticks(range(len(names)), names)
        ax.set_xlabel("D0 perturbations")
        ax.set_ylabel(measure)
        ax.grid(alpha=0.3)
    axes[0].legend()
    save(fig, "BC against DAgger per D0 setting (paper preset; mean, 95% CI, seeds)", stem)


def mean_auroc(run) -> float:
    """The run's detector AUROC on pi_i's evaluation drive, mean over iterations 0..N."""
    return float(run.frame["detector_auroc"].mean())


def gated_table(folders: dict[str, dict]) -> str:
    head = ["setting / detector", "algorithm", "seeds", "test-track l2", "stress off-road/km",
            "expert labels (of budget)", "capped iterations per seed",
            "detector AUROC per seed (mean over iterations)", "detector AUROC"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, runs in folders.items():
        for algo in (a for a in GATED_ORDER if a in runs):
            seeds = sorted(runs[algo], key=lambda r: r.seed)
            loop = yaml.safe_load(seeds[0].run_dir.config.read_text())["loop"]
            budget = loop["queries_per_iteration"] * loop["iterations"]
            aurocs = [mean_auroc(r) for r in seeds]
            cells = [name, runs[algo][0].summary["algo"], ", ".join(str(r.seed) for r in seeds)]
            for value in MEASURES.values():
                cells.append(fmt_ci(*mean_ci(list(by_seed(seeds, value).values()))[:2], 3))
            cells.append(" / ".join(f"{r.summary['queries_total']:.0f}" for r in seeds)
                         + f" (of {budget})")
            cells.append(" / ".join(str(len(r.summary["capped_iterations"])) for r in seeds))
            cells.append(" / ".join(f"{a:.3f}" for a in aurocs))
            cells.append(fmt_ci(*mean_ci(aurocs)[:2], 3))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def auroc_figure(folders: dict[str, dict], stem: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gated = ("safedagger", "selective")
    fig, axes = plt.subplots(1, len(gated), figsize=(10, 4.2), sharey=True)
    for ax, algo in zip(axes, gated, strict=True):
        for k, (name, runs) in enumerate(folders.items()):
            if algo not in runs:
                continue
            frames = [run.frame["detector_auroc"] for run in runs[algo]]
            mean = sum(frames) / len(frames)
            ax.plot(mean.index, mean.values, marker="o", ms=3, color=f"C{k}",
                    linestyle="-" if "own_drive" in name else "--",
                    label=f"{name} ({len(frames)} seeds)")
        ax.axhline(0.8, color="grey", lw=0.8, ls=":")
        ax.axhline(0.5, color="grey", lw=0.8)
        ax.set_title(NAMES_GATED[algo])
        ax.set_xlabel("iteration i")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="lower right")  # each panel its own folders and seeds
    axes[0].set_ylabel("detector AUROC on pi_i's own drive")
    save(fig, "Where the unsafe detector learns (paper preset; mean over seeds)", stem)


NAMES_GATED = {"safedagger": "SafeDAgger", "selective": "Selective SafeDAgger"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="+", help="NAME=FOLDER, one per D0 setting")
    parser.add_argument("--figure", type=Path, help="write the figure to this stem")
    parser.add_argument("--gated", nargs="*", default=[],
                        help="NAME=FOLDER, one per setting and detector")
    args = parser.parse_args()
    study = settings(args.settings)
    print(table(study))
    if args.figure:
        figure(study, args.figure)
    if args.gated:
        folders = {}
        for pair in args.gated:
            name, _, folder = pair.partition("=")
            folders[name] = discover_runs(Path(folder))[0]
        print()
        print(gated_table(folders))
        if args.figure:
            auroc_figure(folders, args.figure.with_name(args.figure.name + "_auroc"))


if __name__ == "__main__":
    main()
