"""A run's manifest: the digest of every file each committed iteration wrote, so that
``--resume`` reads only files it can tie to the run that wrote them.

``<run>/manifest.json``::

    {"format": "sdagger-manifest-v1", "since": 0,
     "iterations": {"0": {"iter_000/policy_0.pt": {"bytes": 123, "sha256": "..."}, ...},
                    "1": {"data/shard_00000.npz": {...}, "iter_001/policy_0.pt": {...}, ...}}}

Iteration i's files (:func:`iteration_files`): everything in ``iter_<i>/`` (pi_i's
``policy_*.pt`` members, its ``detector.pt``, ``eval_states.npz``), what the algorithm kept
(``algorithm_state/iter_<i>.npz``), the shard of D' that round i aggregated
(``data/shard_<i-1>.npz``) and pi_i's own drive (``detector_data/shard_<i>.npz``). They are
recorded (:func:`record`) before the iteration's row of iterations.csv, its commit point, so
every committed row has its record; a record past the last row is a commit cut short, written
again when the iteration is done again.

``since`` is the first iteration recorded: a run begun before manifests existed records the
iterations it commits from its resume on, and the ones before stay unverified (the log says
so). :func:`verify` is what ``--resume`` calls before it writes anything.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path, PurePosixPath

from sdagger_cli.data.store import shard_name
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json, read_bounded
from sdagger_cli.runs.rundir import RunDir

FORMAT = "sdagger-manifest-v1"
MAX_BYTES = 16 << 20
"""A manifest larger than this is not one of ours (a paper run's is a few KiB)."""
SHA256 = re.compile(r"^[0-9a-f]{64}$")
REMEDY = "rerun with --force to start the run again"


def digest(path: Path) -> dict:
    """``path``'s size and sha256, as the manifest records them."""
    with open(path, "rb") as handle:
        sha = hashlib.file_digest(handle, "sha256").hexdigest()
    return {"bytes": path.stat().st_size, "sha256": sha}


def iteration_files(run: RunDir, iteration: int) -> list[Path]:
    """The files iteration ``iteration`` of ``run`` wrote (module docstring), those there."""
    folder = run.iteration_dir(iteration)
    files = sorted(p for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
    files.append(run.algorithm_state(iteration))
    if iteration >= 1:
        files.append(run.data / shard_name(iteration - 1))
    files.append(run.algorithm_data / shard_name(iteration))
    return [path for path in files if path.is_file()]


def _relative(run: RunDir, path: Path) -> str:
    return path.relative_to(run.path).as_posix()


def record(run: RunDir, iteration: int) -> None:
    """Record iteration ``iteration``'s files in the manifest, dropping any record past it (a
    commit cut short); the manifest starts here for a run that had none."""
    manifest = read_manifest(run.manifest) if run.manifest.is_file() else \
        {"format": FORMAT, "since": iteration, "iterations": {}}
    kept = {key: files for key, files in manifest["iterations"].items()
            if int(key) < iteration}
    kept[str(iteration)] = {_relative(run, path): digest(path)
                            for path in iteration_files(run, iteration)}
    manifest["iterations"] = kept
    manifest["since"] = min(manifest["since"], iteration)
    atomic_write_json(run.manifest, manifest)


def verify(run: RunDir, completed: int) -> str | None:
    """Check every file of iterations 0..``completed`` (the committed rows) against the
    manifest: a missing, changed or unrecorded file is one UserInputError line naming it and
    what differs. Returns the line the log takes for iterations no manifest covers (a run
    begun before manifests), or None when every one was verified."""
    if completed < 0:  # no row committed yet: the resume reads none of these files
        return None
    if not run.manifest.is_file():
        return (f"iterations 0-{completed} were written before runs kept a manifest "
                f"({run.manifest.name}): their files are not verified")
    try:
        manifest = read_manifest(run.manifest)
    except UserInputError as error:
        raise UserInputError(f"{error}; {REMEDY}") from None
    since = manifest["since"]
    if since > completed + 1:
        raise UserInputError(f"{run.manifest}: since: {since} is past iteration "
                             f"{completed + 1}, the next one iterations.csv would commit; "
                             f"{REMEDY}")
    for iteration in range(since, completed + 1):
        files = manifest["iterations"].get(str(iteration))
        if files is None:
            raise UserInputError(f"{run.manifest}: iterations: no record of iteration "
                                 f"{iteration}, which iterations.csv commits; {REMEDY}")
        _check_iteration(run, iteration, files)
    if since == 0:
        return None
    return (f"iterations 0-{since - 1} were written before runs kept a manifest "
            f"({run.manifest.name} begins at {since}): their files are not verified")


def _check_iteration(run: RunDir, iteration: int, files: dict) -> None:
    there = {_relative(run, path) for path in iteration_files(run, iteration)}
    for name, recorded in files.items():
        path = run.path / name
        if not path.is_file():
            raise UserInputError(f"{path}: missing, but {run.manifest.name} records it for "
                                 f"iteration {iteration}; {REMEDY}")
        found = digest(path)
        if found != recorded:
            raise UserInputError(
                f"{path}: not the file this run wrote at iteration {iteration} "
                f"({run.manifest.name} records {recorded['bytes']} bytes, sha256 "
                f"{recorded['sha256'][:16]}..., it has {found['bytes']} bytes, sha256 "
                f"{found['sha256'][:16]}...): damaged or from another run; {REMEDY}")
    unrecorded = sorted(there - set(files))
    if unrecorded:
        raise UserInputError(f"{run.path / unrecorded[0]}: not in {run.manifest.name}'s record "
                             f"of iteration {iteration}, so not a file this run wrote there; "
                             f"remove it, or {REMEDY}")


def read_manifest(path: Path) -> dict:
    """The manifest at ``path``, every field checked: one UserInputError line naming the
    file and the field otherwise."""
    data = read_bounded(path, MAX_BYTES, "a run manifest")
    try:
        manifest = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as error:
        raise UserInputError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise UserInputError(f"{path}: format: not {FORMAT!r}, so not a run manifest")
    since = manifest.get("since")
    if isinstance(since, bool) or not isinstance(since, int) or since < 0:
        raise UserInputError(f"{path}: since: {since!r} is not a non-negative integer")
    iterations = manifest.get("iterations")
    if not isinstance(iterations, dict):
        raise UserInputError(f"{path}: iterations: not a mapping of iterations to files")
    for key, files in iterations.items():
        where = f"{path}: iterations.{key}"
        if not (key.isdecimal() and key == str(int(key)) and int(key) >= since):
            raise UserInputError(f"{where}: not an iteration number from since ({since}) on")
        if not isinstance(files, dict):
            raise UserInputError(f"{where}: not a mapping of files to digests")
        for name, entry in files.items():
            _check_entry(f"{where}.{name}", name, entry)
    return manifest


def _check_entry(where: str, name: str, entry) -> None:
    parts = PurePosixPath(name).parts
    if name.startswith("/") or not parts or ".." in parts or "\\" in name:
        raise UserInputError(f"{where}: not a path inside the run folder")
    if not isinstance(entry, dict) or set(entry) != {"bytes", "sha256"}:
        raise UserInputError(f"{where}: not {{bytes, sha256}}")
    size = entry["bytes"]
    if isinstance(size, bool) or not isinstance(size, int) or size < 0:
        raise UserInputError(f"{where}.bytes: {size!r} is not a size in bytes")
    if not isinstance(entry["sha256"], str) or not SHA256.match(entry["sha256"]):
        raise UserInputError(f"{where}.sha256: not 64 lowercase hexadecimal digits")
