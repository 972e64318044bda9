"""The commands that run many jobs: a grid of algorithms x seeds (``compare``), a declared
sweep (``study``) and the main job (``demo``). Each plans first, so that every mistake is
refused before the results folder is made."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.cli.options import Address, Executor, Overrides, PlanOnly, Results, Workers
from sdagger_cli.errors import escaped
from sdagger_cli.outputs import make_results, results_base

MAX_SEEDS = 1000
"""compare --seeds."""
ALL_ALGOS = "all"
"""compare's default: every registered algorithm (`sdagger algos`)."""


def compare(
    algos: Annotated[str, typer.Option(
        "--algos", help="Comma-separated algorithm names, or all (every one `sdagger algos` "
                        "lists).")] = ALL_ALGOS,
    seeds: Annotated[int, typer.Option("--seeds", min=1, max=MAX_SEEDS,
                                       help="Seeds 0..N-1.")] = 1,
    executor: Executor = "local",
    address: Address = None,
    workers: Workers = 2,
    results: Results = None,
    plan_only: PlanOnly = False,
    overrides: Overrides = None,
) -> None:
    """Run the grid of algorithms x seeds as independent jobs; finished jobs are skipped."""
    from sdagger_cli.api import plan_grid

    names = [a.strip() for a in algos.split(",") if a.strip()]
    grid = plan_grid(None if names == [ALL_ALGOS] else names, seeds, overrides or [],
                     results or Path("results"), executor, workers)
    if plan_only:
        print("\n".join(escaped(line) for line in grid.lines()))
        return
    make_results(results_base(results))
    grid.run(address)
    print(f"results: {escaped(grid.folder)}  (next: sdagger report {escaped(grid.folder)})")


def study(
    spec: Annotated[Path, typer.Argument(help="A study spec, e.g. studies/regime_v4.yaml.")],
    executor: Executor = "local",
    address: Address = None,
    workers: Workers = 2,
    results: Results = None,
    plan_only: PlanOnly = False,
) -> None:
    """Run a declared sweep (settings x algorithms x seeds) and write its table and figure."""
    from sdagger_cli.tools.study import plan, run

    planned = plan(spec, results or Path("results"), executor, workers)
    for line in planned.lines():
        print(escaped(line))
    if plan_only:
        return
    make_results(results_base(results))
    run(planned, address)


def demo(
    results: Results = None,
    workers: Workers = 2,
    overrides: Overrides = None,
) -> None:
    """The main job: the paper's five algorithms on the demo preset, the report, track maps
    and videos."""
    from sdagger_cli.tools.demo import plan_demo, run_demo

    demo_plan = plan_demo(results or Path("results"), workers, overrides or [])
    make_results(results_base(results))
    run_demo(demo_plan)
