"""Atomic file writes: write a temporary file beside the target, then replace it.

The temporary file is ``.<stem>.sdagger-<8 random characters><suffix>`` (:data:`TEMP_NAME`:
a name no user file has, so only the project's own are ever removed), and its
writer holds an exclusive ``flock`` on it until it is moved into place. A writer killed
before that (SIGKILL, a power cut) leaves it behind, unlocked: the next atomic write into
the same folder removes every such file that no live process holds
(:func:`remove_stale_temps`), so a folder never keeps a killed write's leftovers.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from sdagger_cli.errors import RunFailed, UserInputError

TEMP_MARK = "sdagger-"
TEMP_NAME = re.compile(r"^\.(?P<stem>.+)\.sdagger-[a-z0-9_]{8}(?P<suffix>\.[^.]+)?$")
"""The names :func:`atomic_write` gives its temporary files (:data:`TEMP_MARK` and
tempfile.mkstemp's 8 random characters between the target's stem and suffix)."""


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove the temporary files of :func:`atomic_write` in ``folder`` whose writer is gone
    (no process holds their lock); returns them. A file another process is writing, or one
    that cannot be locked or removed, is left alone."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not TEMP_NAME.match(entry.name):
            continue
        try:
            if not entry.is_file(follow_symlinks=False):
                continue
            fd = os.open(entry.path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held: a live writer's
            if os.fstat(fd).st_ino == os.stat(entry.path, follow_symlinks=False).st_ino:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
        finally:
            os.close(fd)  # releases the lock
    return removed


def _locked_temp(path: Path) -> tuple[int, Path]:
    """A new temporary file beside ``path``, flock-ed by this process (module docstring)."""
    while True:
        fd, name = tempfile.mkstemp(prefix=f".{path.stem}.{TEMP_MARK}", suffix=path.suffix,
                                    dir=path.parent)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # a file system without locks: no cleanup can take it either
            return fd, Path(name)
        if os.fstat(fd).st_nlink:  # not removed as stale between its creation and the lock
            return fd, Path(name)
        os.close(fd)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)``, then move the temporary file onto ``path`` in one step; the
    folder's stale temporary files (:func:`remove_stale_temps`) are removed first.

    An OSError names its place (:func:`place`): a write into an open file (numpy's, a
    full disk's ENOSPC) raises one without a filename, and one naming the temporary file
    names a file that is gone by the time the user reads it."""
    path = Path(path)
    try:
        _atomic_write(path, write)
    except OSError as error:
        place(error, path)
        raise


def place(error: OSError, path: Path) -> None:
    """Give ``error`` ``path`` as its filename where it has none or names one of
    :func:`atomic_write`'s temporary files (which is gone once the error is read)."""
    name = error.filename
    if name is None or (isinstance(name, str | Path) and TEMP_NAME.match(Path(name).name)):
        error.filename = str(path)


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path.parent)
    fd, tmp = _locked_temp(path)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """The bytes of ``path``, refused in one line (UserInputError) when it is a directory,
    cannot be read, or holds more than ``limit`` bytes (checked before reading, and again
    while reading, for a file that grows). ``what`` names the file's kind in messages."""
    path = Path(path)
    too_big = f"is too big for {what} (at most {_size(limit)})"
    try:
        info = path.stat()
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(info.st_mode):  # a FIFO or a device would block or never end
            raise UserInputError(f"{path}: is not a regular file, not {what}")
        size = info.st_size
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


def read_npz(path: Path) -> dict:
    """An ``.npz`` of :func:`atomic_write_npz` as a dict of arrays (no pickles); one line when
    it is not one."""
    import zipfile

    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise UserInputError(f"{path}: not a readable .npz file ({error})") from None


def atomic_write_npz(path: Path, arrays: dict) -> None:
    """numpy arrays as one compressed ``.npz``, written atomically."""
    import numpy as np

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    atomic_write(path, write)


class PlainYamlLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader (plain data only, no Python objects) that also refuses what a
    hand-written file of ours (a track, a study spec) never needs: aliases (``*name``, so no
    self-referencing or exponentially expanding documents), merge keys, duplicate keys, and
    nesting deeper than ``max_nesting``. ``what`` names the file's kind in messages."""

    what = "this file"
    max_nesting = 16

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"YAML aliases (*{event.anchor}) are not allowed in {self.what}",
                event.start_mark)
        self._depth += 1
        try:
            if self._depth > self.max_nesting:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {self.max_nesting} levels",
                    self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen: set = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise yaml.constructor.ConstructorError(
                    None, None, f"merge keys (<<) are not allowed in {self.what}",
                    key_node.start_mark)
            if isinstance(key_node, yaml.ScalarNode):
                if key_node.value in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key_node.value!r}", key_node.start_mark)
                seen.add(key_node.value)
        return super().construct_mapping(node, deep)


def read_plain_yaml(path: Path, what: str, max_bytes: int, max_nesting: int = 16) -> Any:
    """The parsed YAML of ``path``, refused in one line naming the file when it is bigger
    than ``max_bytes`` (checked before reading), not UTF-8 text, or not plain YAML
    (:class:`PlainYamlLoader`); ``what`` names the file's kind ("a track file")."""
    loader = type("Loader", (PlainYamlLoader,), {"what": what, "max_nesting": max_nesting})
    data = read_bounded(path, max_bytes, what)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        byte = data[error.start]
        raise UserInputError(
            f"{path}: not a text (UTF-8) file: byte {error.start} is 0x{byte:02x}"
        ) from None
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.reader.ReaderError as error:
        raise UserInputError(
            f"{path}: not a text file (control character #x{error.character:04x} at "
            f"position {error.position})"
        ) from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(error, "problem", None) or ""
        detail = f": {problem}" if problem else ""
        raise UserInputError(f"{path}: not valid YAML{where}{detail}") from None
    except (RecursionError, ValueError, OverflowError) as error:  # e.g. an int of 5000 digits
        raise UserInputError(f"{path}: not a readable YAML file ({error})") from None
