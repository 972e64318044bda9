"""The experiment tracker (``logger=tensorboard``): a run's figures as TensorBoard scalars.

Every numeric column of each committed iterations.csv row (:class:`IterationRow`) is written
under ``iterations/<column>`` at step = the iteration, and at the end every number of
summary.json's totals, ``test`` and ``stress`` figures under ``summary/``, ``test/<track>/``
and ``stress/<track>/``, into ``<run>/tb/``. ``tensorboard --logdir results/`` then shows every
run of a compare side by side, one per ``<experiment>/<algo>/seed_<S>``. The tracker only
reads what the run has already computed: it changes no metric. ``logger=none`` (the default)
writes nothing.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sdagger_cli.runs.records import IterationRow


def _numbers(tree: Any, prefix: str) -> Iterator[tuple[str, float]]:
    """Every int, float or bool leaf of a JSON-like tree, as (tag, value); None is skipped."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _numbers(value, f"{prefix}/{key}" if prefix else str(key))
    elif isinstance(tree, bool | int | float) and tree is not None:
        yield prefix, float(tree)


class Tracker:
    """Does nothing: the ``logger=none`` tracker, and the interface of the others."""

    def iteration(self, row: IterationRow) -> None:
        """Called once a row is committed to iterations.csv."""

    def final(self, summary: dict[str, Any], step: int) -> None:
        """Called once summary.json is written; ``step``: the last iteration."""

    def close(self) -> None:
        """Flush and release the writer."""


class TensorBoardTracker(Tracker):
    """Scalars into ``folder`` with torch's TensorBoard SummaryWriter (the ``tb`` extra)."""

    def __init__(self, folder: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(log_dir=str(folder))

    def iteration(self, row: IterationRow) -> None:
        for column, value in row.flat().items():
            if column != "iteration" and isinstance(value, bool | int | float):
                self.writer.add_scalar(f"iterations/{column}", float(value), row.iteration)
        self.writer.flush()

    def final(self, summary: dict[str, Any], step: int) -> None:
        totals = {k: v for k, v in summary.items()
                  if k not in ("seed", "test", "stress", "test_mean_l2")}
        for group, tree in (("summary", totals), ("test", summary.get("test", {})),
                            ("stress", summary.get("stress", {}))):
            for tag, value in _numbers(tree, group):
                self.writer.add_scalar(tag, value, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def make_tracker(logger: str, run_path: Path) -> Tracker:
    """The tracker ``logger`` names, writing under ``<run_path>/tb``."""
    if logger == "tensorboard":
        return TensorBoardTracker(run_path / "tb")
    return Tracker()
