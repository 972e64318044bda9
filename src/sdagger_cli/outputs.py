"""Output paths checked up front (principle: check everything a run needs before the work
starts): a folder that can be created, an output file with the right suffix, the --results
folder, each failure one UserInputError line naming the option and the path. Nothing is
created here but the --results folder, by :func:`make_results`, once every other check of a
command has passed."""

from __future__ import annotations

import os
from pathlib import Path

from sdagger_cli.errors import UserInputError, escaped


def creatable(folder: Path, option: str, given: Path, what: str) -> None:
    """``folder``'s nearest existing ancestor is a writable directory, so ``folder`` (and the
    ones above it) can be created later, once everything else has been checked: a probe file
    is created there and removed at once (permissions alone do not tell: root may write
    anywhere but /sys or a read-only mount). Errors name ``option`` and the path as
    ``given``."""
    import tempfile

    existing = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if existing is None:
        return
    if not existing.is_dir():
        raise UserInputError(f"{option} {escaped(given)}: {escaped(existing)} is a file, not a "
                             "directory")
    problem = None if os.access(existing, os.W_OK | os.X_OK) else "not writable"
    if problem is None:
        try:
            with tempfile.TemporaryFile(dir=existing, prefix=".sdagger-probe-"):
                pass
        except OSError as error:
            problem = f"not writable: {error.strerror or error}"
    if problem is not None:
        raise UserInputError(f"{option} {escaped(given)}: cannot write {what} there "
                             f"({escaped(existing)} is {problem})")


def output_path(path: Path, suffixes: tuple[str, ...], option: str) -> Path:
    """Check an output path up front: right suffix, not a directory, its folder creatable and
    writable. Nothing is created here: the writer makes the folder when it writes."""
    if path.suffix.lower() not in suffixes:
        raise UserInputError(f"{option} {escaped(path)}: expected a file ending in "
                             f"{' or '.join(suffixes)}")
    if path.is_dir():
        raise UserInputError(f"{option} {escaped(path)}: is a directory")
    creatable(path.parent, option, path, "a file")
    return path


def results_base(results: Path | None) -> Path:
    """The --results folder, checked but not created: an existing folder, or one that can be
    made (no file in the way, a writable ancestor). Call :func:`make_results` once every
    other check has passed."""
    base = Path("results") if results is None else results
    if base.exists() and not base.is_dir():
        raise UserInputError(f"--results {base}: is a file, not a directory")
    creatable(base, "--results", base, "results")
    return base


def make_results(base: Path) -> Path:
    """Create the --results folder (and its parents), now that everything else is checked."""
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UserInputError(
            f"--results {base}: cannot be created ({error.strerror or error})"
        ) from None
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserInputError(f"--results {base}: not writable")
    return base
