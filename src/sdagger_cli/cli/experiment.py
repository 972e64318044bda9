"""``sdagger run``: one algorithm on one seed, Algorithm 1 of the paper, in this process."""

from __future__ import annotations

from typing import Annotated

import typer

from sdagger_cli.cli.options import Overrides, Results, Seed
from sdagger_cli.errors import escaped
from sdagger_cli.outputs import make_results, results_base


def _algorithm_name(name: str) -> str:
    """``name`` once the registry knows it: an unknown one is refused with the known ones."""
    from sdagger_cli.algorithms import get_algorithm

    get_algorithm(name)
    return name


def run(
    algo: Annotated[str, typer.Option("--algo", help="Algorithm name (see `sdagger algos`).")],
    seed: Seed = 0,
    results: Results = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue an unfinished run.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Delete an existing run first.")] = False,
    overrides: Overrides = None,
) -> None:
    """One algorithm, one seed: D0, pi_0, N aggregation iterations, the best pi_i on the tests."""
    from sdagger_cli.api import load_config
    from sdagger_cli.runs.loop import Run

    config = load_config(overrides or [], _algorithm_name(algo))
    base = results_base(results)
    # Building the run makes every check (the config, the algorithm, the run directory that
    # exists without --resume or --force) and writes nothing, so each refusal comes before
    # the results folder is made.
    experiment = Run(config, seed, base / config.experiment, resume, force)
    make_results(base)
    summary = experiment.execute()
    run_dir = experiment.dir.path
    tests = ", ".join(f"{k} {v:.4f}" for k, v in summary["test_mean_l2"].items())
    print(f"{summary['algo']} seed {seed}: {summary['queries_total']} queries, best iteration "
          f"{summary['best_iteration']}, test mean l2: {tests}  ({summary['wall_s']:.0f} s)")
    print(f"run directory: {escaped(run_dir)}")
