"""What a study cost, from its records alone (``sdagger report FOLDER --cost``): per seed and
per algorithm, on the host each run's log names.

Per run: its summary's ``wall_s`` (the job's minutes at ``train.threads`` torch threads,
one by default, so CPU-minutes) and its log's span (the first line's time to the last).
Per seed that every algorithm of the folder finished: the seed's wall span (its runs' first
log line to their last, so two workers' overlap counts once, and runs made on different days
make it long), the sum of its jobs' minutes and
its longest job. A run whose log says "resuming" was interrupted and its span holds the pause:
its seed is marked, and the median span leaves it out. The host is each log's first line
(``host: <CPU model> (AMX or no AMX); torch ..., CPU capability ..., N thread(s)``, runs.loop;
logs older than the AMX note lack it), so a table never hides that two machines made one
folder."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime

import pandas as pd

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_bounded
from sdagger_cli.runs.rundir import LOG_STAMP as STAMP

MAX_LOG_BYTES = 16 << 20
"""A run's log is a few KiB; one over 16 MiB is refused unread."""


def log_facts(path) -> dict:
    """(start, end, resumed, host) of one run's log: its first and last stamped lines, whether
    any line says the run was resumed, and the first line's ``host:`` text ('' when absent).
    One UserInputError line when the file is not a log of stamped lines."""
    text = read_bounded(path, MAX_LOG_BYTES, "a run's log").decode("utf-8", "replace")
    stamped = []
    for line in text.splitlines():
        try:
            stamped.append((datetime.strptime(line[:19], STAMP), line[20:]))
        except ValueError:
            continue  # a message's continuation line (a traceback's, a table's)
    if not stamped:
        raise UserInputError(f"{path}: no line starts with a time stamp ({STAMP}), so the "
                             "run's span is unknown")
    first = stamped[0][1]
    return {"start": stamped[0][0], "end": stamped[-1][0],
            "resumed": any("resuming" in message for _, message in stamped),
            "host": first.removeprefix("host: ") if first.startswith("host: ") else ""}


def job_costs(runs: Mapping[str, Sequence]) -> pd.DataFrame:
    """One row per finished run (report.read.Run): algo, seed, minutes (its wall_s), its
    log's start, end, resumed and host (:func:`log_facts`)."""
    jobs = [{"algo": algo, "seed": run.seed, "minutes": run.summary["wall_s"] / 60,
             **log_facts(run.run_dir.log)}
            for algo, found in sorted(runs.items()) for run in found]
    return pd.DataFrame(jobs, columns=["algo", "seed", "minutes", "start", "end", "resumed",
                                       "host"])


def seed_costs(jobs: pd.DataFrame) -> pd.DataFrame:
    """One row per seed that every algorithm of ``jobs`` finished (:func:`job_costs`), by
    seed: its wall span, the sum of its jobs' minutes, its longest job and whether any of
    its runs was resumed."""
    algos = jobs["algo"].nunique()
    rows = []
    for seed, runs in jobs.groupby("seed"):
        if runs["algo"].nunique() < algos:
            continue
        longest = runs.loc[runs["minutes"].idxmax()]
        rows.append({"seed": seed,
                     "span min": (runs["end"].max() - runs["start"].min()).total_seconds() / 60,
                     "job min, sum": runs["minutes"].sum(),
                     "longest job": f"{longest['algo']} {longest['minutes']:.1f}",
                     "resumed": bool(runs["resumed"].any())})
    return pd.DataFrame(rows, columns=["seed", "span min", "job min, sum", "longest job",
                                       "resumed"]).set_index("seed")


AMX_TAG = re.compile(r" \((?:no )?AMX\);")


def same_hosts(hosts: Iterable[str]) -> list[str]:
    """The distinct hosts, sorted; a log older than the AMX note names the same machine as
    one with it, so the two are one host, named with the note."""
    named: dict[str, str] = {}
    for host in hosts:
        key = AMX_TAG.sub(";", host)
        if key not in named or AMX_TAG.search(host):
            named[key] = host
    return sorted(named.values())


def cost_markdown(runs: Mapping[str, Sequence], folder: str) -> str:
    """cost.md: the hosts, the per-seed table, the medians, and each algorithm's job minutes
    (median, min, max over its seeds)."""
    jobs = job_costs(runs)
    hosts = same_hosts(host or "unnamed (a log of before the host line)"
                       for host in jobs["host"])
    lines = [f"# What {folder} cost", "",
             f"From its records alone (`sdagger report {folder} --cost`): minutes throughout. "
             f"Host{'s' if len(hosts) > 1 else ''} (the logs' first line): "
             f"{'; '.join(hosts)}.", ""]
    seeds = seed_costs(jobs)
    if seeds.empty:
        lines += ["No seed that every algorithm finished: no per-seed table.", ""]
    else:
        lines += [seeds.to_markdown(floatfmt=".1f"), ""]
        clean = seeds.loc[~seeds["resumed"].astype(bool), "span min"]
        lines.append(f"Median span of an uninterrupted seed: {clean.median():.1f} min "
                     f"({len(clean)} of {len(seeds)} seeds)." if len(clean) else
                     "Every seed was resumed: no uninterrupted span.")
        lines += [f"Median job minutes summed over a seed: "
                  f"{seeds['job min, sum'].median():.1f}.", ""]
    per_algo = jobs.groupby("algo")["minutes"].agg(["median", "min", "max"])
    per_algo["seeds"] = jobs.groupby("algo")["seed"].count()
    lines += [per_algo.sort_values("median", ascending=False).to_markdown(
        floatfmt=("", ".1f", ".1f", ".1f", ".0f")), ""]
    return "\n".join(lines)
