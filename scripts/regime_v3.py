"""Protocol 3's regime table and figure (report.regime): DAgger - BC per DAgger setting
(a results folder each) and selection rule, from the records alone.

    PYTHONPATH=src .venv/bin/python scripts/regime_v3.py --bc linear \\
        linear=results/regime3/linear/paper indicator=results/regime3/indicator/paper \\
        exponential=results/regime3/exponential/paper --figure docs/figures/regime_v3
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sdagger_cli.report.read import discover_runs
from sdagger_cli.report.regime import cell_rows, regime_figure, regime_markdown


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cells", nargs="+", help="NAME=FOLDER, a DAgger setting each")
    parser.add_argument("--bc", required=True, help="the cell whose BC runs the others take")
    parser.add_argument("--figure", type=Path, help="write the per-iteration figure here")
    args = parser.parse_args()
    cells = {}
    for pair in args.cells:
        name, _, folder = pair.partition("=")
        cells[name] = discover_runs(Path(folder))[0]
    print(regime_markdown(cell_rows(cells, args.bc)), end="")
    if args.figure:
        for path in regime_figure(cells, args.bc, args.figure):
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
