"""What a study cost, from its committed records alone: per seed and per algorithm.

    .venv/bin/python scripts/study_cost.py results/paper

Per seed that every algorithm of the folder finished: the wall span of the seed (first line
of any of its runs' log.txt to the last, so two workers' overlap counts once), the sum of its
jobs' ``wall_s`` (summary.json: CPU-minutes at one torch thread a job) and its longest job.
A seed whose log says "resuming" was interrupted, and its span holds the pause: it is marked,
and the spans' median leaves it out. Then each algorithm's median job minutes over seeds.
Minutes throughout; the machine is whatever made the records (docs/results.md names it).
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path

import pandas as pd

STAMP = "%Y-%m-%d %H:%M:%S"
"""How runs.tracker stamps each log line (its first 19 characters)."""


def log_span(log: Path) -> tuple[datetime, datetime, bool]:
    """(first line's time, last line's time, whether the run was resumed) of one log.txt."""
    lines = [line for line in log.read_text().splitlines() if line.strip()]
    first, last = (datetime.strptime(line[:19], STAMP) for line in (lines[0], lines[-1]))
    return first, last, any("resuming" in line for line in lines)


def seed_rows(folder: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(one row per complete seed, one row per finished job)."""
    algos = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name != "report"
                   and not p.name.startswith("_"))
    jobs = []
    for algo in algos:
        for run in sorted((folder / algo).glob("seed_*")):
            if not (run / "DONE").is_file():
                continue
            first, last, resumed = log_span(run / "log.txt")
            wall = json.loads((run / "summary.json").read_text())["wall_s"] / 60
            jobs.append({"algo": algo, "seed": int(run.name.removeprefix("seed_")),
                         "start": first, "end": last, "resumed": resumed, "minutes": wall})
    frame = pd.DataFrame(jobs)
    complete = frame.groupby("seed")["algo"].nunique() == len(algos)
    frame = frame[frame["seed"].isin(complete[complete].index)]
    seeds = frame.groupby("seed").apply(lambda g: pd.Series({
        "span min": (g["end"].max() - g["start"].min()).total_seconds() / 60,
        "job min, sum": g["minutes"].sum(),
        "longest job": f"{g.loc[g['minutes'].idxmax(), 'algo']} "
                       f"{g['minutes'].max():.1f}",
        "resumed": bool(g["resumed"].any())}), include_groups=False)
    return seeds, frame


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a study folder, e.g. results/paper")
    args = parser.parse_args(argv)
    seeds, jobs = seed_rows(args.folder)
    if seeds.empty:
        print(f"{args.folder}: no seed that every algorithm finished", file=sys.stderr)
        return 1
    print(seeds.to_markdown(floatfmt=".1f"))
    clean = seeds.loc[~seeds["resumed"].astype(bool), "span min"]
    print(f"\nmedian span of an uninterrupted seed: "
          f"{clean.median():.1f} min ({len(clean)} of {len(seeds)} seeds)" if len(clean) else
          "\nevery seed was resumed: no uninterrupted span")
    print(f"median job minutes summed over a seed: {seeds['job min, sum'].median():.1f}\n")
    per_algo = jobs.groupby("algo")["minutes"].agg(["median", "min", "max"])
    per_algo["seeds"] = jobs.groupby("algo")["seed"].count()
    print(per_algo.sort_values("median", ascending=False).to_markdown(
        floatfmt=("", ".1f", ".1f", ".1f", ".0f")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
