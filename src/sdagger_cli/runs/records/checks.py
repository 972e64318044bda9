"""The value checks of the run record (runs.records): one UserInputError line naming the file
and the field for every value a record may hold, and the bounded read of a record file."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_bounded

MAX_RECORD_BYTES = 16 << 20
"""An iterations.csv or summary.json is a few KiB; one over 16 MiB is refused unread."""
MAX_COUNT = 10**12
"""The largest count a record may hold (queries, steps, samples): far above any real run."""


class RecordInvalid(RuntimeError):
    """The writer built a record its own schema refuses: a bug, never the user's input."""


def _read_record(path: Path, what: str) -> str:
    """A record file's text: refused in one line when it is not a file, too big (checked
    before reading) or not UTF-8 text."""
    data = read_bounded(path, MAX_RECORD_BYTES, what)
    try:
        return data.decode("utf-8-sig")  # a byte-order mark (a spreadsheet's save) is no data
    except UnicodeDecodeError:
        raise UserInputError(f"{path}: not {what} (not UTF-8 text)") from None


def _shown(value: Any) -> str:
    """A value as a message shows it: a JSON kind for containers, a short repr otherwise."""
    text = repr(value)
    if len(text) <= 60:
        return text
    return f"a JSON {_json_kind(value)}" if isinstance(value, dict | list) else text[:40] + "..."


def check_number(value: Any, kind: str, key: str, where: str, lo: float | None = 0,
                 hi: float | None = None, null: bool = False) -> None:
    """``value`` is an ``int`` (no bool) or a finite ``float`` (an int too) within [lo, hi];
    None only where ``null`` (undefined). One UserInputError line otherwise."""
    if value is None:
        if null:
            return
        raise UserInputError(f"{where}: {key} is null, expected a number")
    want = "an integer" if kind == "int" else "a number"
    if isinstance(value, bool) or not isinstance(value, int | float) or (
            kind == "int" and not isinstance(value, int)):
        raise UserInputError(f"{where}: {key} is not {want}: {_shown(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise UserInputError(f"{where}: {key} is not a finite number: {value!r}")
    if hi is None and kind == "int":
        hi = MAX_COUNT
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        bounds = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
        raise UserInputError(f"{where}: {key} is {_shown(value)}, outside {bounds}")


_NAME = re.compile(r"^[^\x00-\x1f\x7f]{1,200}$")
"""A name from a record (a track): printable, one line, at most 200 characters."""


def _check_name(name: Any, key: str, where: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise UserInputError(f"{where}: {key} has a key that is not a plain name: "
                             f"{_shown(name)}")


@dataclass(frozen=True)
class Num:
    """A number (:func:`check_number`)."""

    kind: str = "float"
    lo: float | None = 0.0
    hi: float | None = None
    null: bool = False

    def check(self, value: Any, key: str, where: str) -> None:
        check_number(value, self.kind, key, where, self.lo, self.hi, self.null)


@dataclass(frozen=True)
class Text:
    """A one-line name (the algorithm, the protocol)."""

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, str) or not _NAME.match(value):
            raise UserInputError(f"{where}: {key} is not a one-line name: {_shown(value)}")


@dataclass(frozen=True)
class Flag:
    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, bool):
            raise UserInputError(f"{where}: {key} is not true or false: {_shown(value)}")


@dataclass(frozen=True)
class ListOf:
    item: Any

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, list):
            raise UserInputError(f"{where}: {key} is not a JSON array: {_shown(value)}")
        for i, item in enumerate(value):
            self.item.check(item, f"{key}[{i}]", where)


@dataclass(frozen=True)
class MapOf:
    """An object of name -> ``item`` (tracks)."""

    item: Any

    def check(self, value: Any, key: str, where: str) -> None:
        if not isinstance(value, dict):
            raise UserInputError(f"{where}: {key} is not a JSON object: {_shown(value)}")
        for name, item in value.items():
            _check_name(name, key, where)
            self.item.check(item, f"{key}.{name}", where)


@dataclass(frozen=True, eq=False)
class Obj:
    """An object with exactly these keys (those in ``optional`` may be absent)."""

    keys: dict[str, Any]
    optional: tuple[str, ...] = ()

    def check(self, value: Any, key: str, where: str) -> None:
        prefix = f"{key}." if key else ""
        if not isinstance(value, dict):
            raise UserInputError(f"{where}: {key or 'the file'} is not a JSON object: "
                                 f"{_shown(value)}")
        for name in value:
            if name not in self.keys:
                _check_name(name, key or "the file", where)
                raise UserInputError(f"{where}: unknown key {prefix}{name} (not one "
                                     "`sdagger run` writes)")
        for name, spec in self.keys.items():
            if name in value:
                spec.check(value[name], prefix + name, where)
        for name in self.keys:
            if name not in value and name not in self.optional:
                raise UserInputError(f"{where}: no key {prefix}{name}")



def _json_kind(value: Any) -> str:
    return {list: "array", dict: "object", str: "string", bool: "boolean",
            type(None): "null"}.get(type(value), "number")



def _short(text: str, limit: int = 40) -> str:
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}..."
