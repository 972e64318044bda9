"""``sdagger report``: the paper's tables and figures from a results folder, and the generated
blocks of the Markdown documents that show them."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.errors import UserInputError
from sdagger_cli.outputs import creatable


def report(
    directory: Annotated[Path, typer.Argument(help="An experiment folder, e.g. results/smoke.")]
    = Path("results/default"),
    docs: Annotated[list[Path] | None, typer.Option(
        "--doc", "--readme", help="Also rewrite this folder's generated blocks (between their "
        "marker lines) in this Markdown file, e.g. README.md or docs/results.md; repeatable.")]
    = None,
    tables_only: Annotated[bool, typer.Option(
        "--tables-only", help="Rewrite the tables (and --doc blocks) but draw no figure: each "
        "figure's files stay as they were. Seconds, where the figures of a study take a "
        "minute.")] = False,
    cost: Annotated[bool, typer.Option("--cost", help="Also write report/cost.md: minutes per "
                                       "seed and algorithm, and each log's host.")] = False,
    complete_seeds: Annotated[bool, typer.Option(
        "--complete-seeds", help="Report only the seeds every algorithm has finished (a study "
        "published seed by seed while later seeds run); the rest are named, not missing.")]
    = False,
) -> None:
    """Regenerate the paper's tables and figures from the files of a results folder."""
    from sdagger_cli.api import write_report
    from sdagger_cli.report.read import discover_runs
    from sdagger_cli.report.readme import check_markers, readme_folder, update_doc
    from sdagger_cli.runs.rundir import report_dir

    # Whatever would be refused is refused before any report output, each as one line: a
    # damaged run file (every run is read and checked first), a document without its
    # markers or one not writable, and a report folder that cannot be made.
    found = discover_runs(directory)
    folders = {doc: readme_folder(doc, directory) for doc in docs or []}
    for doc, folder in folders.items():
        check_markers(doc, folder)
    creatable(report_dir(directory), "report", directory, "the report")

    result = write_report(directory, found=found, tables_only=tables_only, cost=cost,
                          complete_seeds_only=complete_seeds)
    print("\n".join(result.lines()))
    for doc, folder in folders.items():
        for kind, changed in update_doc(doc, folder, result.reported, result.tables).items():
            print(f"doc: {doc}, {kind} block of {folder} "
                  f"{'rewritten' if changed else 'unchanged'}")
    if not result.complete:
        raise UserInputError(result.missing_line())
