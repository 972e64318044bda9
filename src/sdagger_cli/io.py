"""Atomic file writes: write a temporary file beside the target, then replace it."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdagger_cli.errors import RunFailed, UserInputError


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)``, then move the temporary file onto ``path`` in one step."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """The bytes of ``path``, refused in one line (UserInputError) when it is a directory,
    cannot be read, or holds more than ``limit`` bytes (checked before reading, and again
    while reading, for a file that grows). ``what`` names the file's kind in messages."""
    path = Path(path)
    too_big = f"is too big for {what} (at most {_size(limit)})"
    try:
        size = path.stat().st_size
        if size > limit:
            raise UserInputError(f"{path}: {size} bytes {too_big}")
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except IsADirectoryError:
        raise UserInputError(f"{path}: is a directory, not {what}") from None
    except OSError as error:
        raise UserInputError(f"{path}: cannot be read ({error.strerror or error})") from None
    if len(data) > limit:
        raise UserInputError(f"{path}: {too_big}")
    return data


def _size(limit: int) -> str:
    return f"{limit >> 20} MiB" if limit >= 1 << 20 and not limit % (1 << 20) else \
        f"{limit // 1024} KiB"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def _non_finite(payload: Any, key: str = "") -> str | None:
    """The key path of the first NaN or infinite number in ``payload``, or None."""
    if isinstance(payload, float):
        return None if payload == payload and abs(payload) != float("inf") else key or "value"
    items = payload.items() if isinstance(payload, dict) else enumerate(payload) \
        if isinstance(payload, list | tuple) else ()
    for name, value in items:
        found = _non_finite(value, f"{key}.{name}" if key else str(name))
        if found is not None:
            return found
    return None


def strict_json(payload: Any, where: str, error: type[Exception] = RunFailed, **options) -> str:
    """``payload`` as standard JSON (``allow_nan=False``): a NaN or infinite number, which
    JSON cannot hold, is one ``error`` line naming ``where`` and the key instead of
    ``NaN``/``Infinity`` in the output. ``options`` go to json.dumps."""
    key = _non_finite(payload)
    if key is not None:
        raise error(f"{where}: {key} is not a finite number (NaN or infinite); no JSON written")
    return json.dumps(payload, allow_nan=False, **options)


def atomic_write_json(path: Path, payload: Any) -> None:
    atomic_write_text(path, strict_json(payload, str(path), indent=2, sort_keys=True) + "\n")


def atomic_write_npz(path: Path, arrays: dict) -> None:
    """numpy arrays as one compressed ``.npz``, written atomically."""
    import numpy as np

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    atomic_write(path, write)
