"""The value checks of the run record (runs.records), on pydantic v2: the kinds a record's
values have (:func:`number`, :data:`NAME`...), one UserInputError line naming the file and the
field for the first value a record gets wrong (:func:`one_line`), and the bounded read of a
record file.

pydantic was chosen over msgspec by measurement (docs/speed.md, "Reading the records"): both
read a ten-seed folder in a small share of the time the CSV parsing and file reads take, and
pydantic's errors carry their kind, place, value and bounds, from which the messages below are
built without parsing text. Every value is checked strictly: no coercion (a bool is no number,
"3" no integer), NaN and infinities refused."""

from __future__ import annotations

import re
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, ConfigDict, Field, StrictBool, TypeAdapter, ValidationError
from pydantic_core import PydanticCustomError

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import read_bounded

MAX_RECORD_BYTES = 16 << 20
"""An iterations.csv or summary.json is a few KiB; one over 16 MiB is refused unread."""
MAX_COUNT = 10**12
"""The largest count a record may hold (queries, steps, samples): far above any real run."""
STRICT = ConfigDict(extra="forbid", strict=True, frozen=True)
"""Every record model's: unknown keys refused, no coercion."""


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


# --------------------------------------------------------------------- value kinds

def _bounds(lo: float | None, hi: float | None) -> str:
    return f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"


def _within(lo: float | None, hi: float | None) -> Callable[[Any], Any]:
    """A check of [lo, hi] whose error names both bounds (pydantic's ge/le name one)."""
    def check(value: Any) -> Any:
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise PydanticCustomError("outside", "outside {bounds}",
                                      {"bounds": _bounds(lo, hi)})
        return value
    return check


@cache
def number(kind: str = "float", lo: float | None = 0, hi: float | None = None,
           null: bool = False) -> Any:
    """An ``int`` (no bool; ``hi`` defaults to :data:`MAX_COUNT`) or a finite ``float`` (an
    int too) within [lo, hi], None only where ``null`` (undefined). The same arguments give
    the same type object, so :func:`check`'s adapter for it is built once."""
    if kind == "int":
        base: Any = Annotated[int, Field(strict=True)]
        hi = MAX_COUNT if hi is None else hi
    else:
        base = Annotated[float, Field(strict=True, allow_inf_nan=False)]
    kind_type = Annotated[base, AfterValidator(_within(lo, hi))]
    return kind_type | None if null else kind_type


NAME_PATTERN = re.compile(r"^[^\x00-\x1f\x7f]{1,200}$")
"""A name in a record (a track, a rule, the algorithm): printable, one line, 1-200 characters."""
NAME = Annotated[str, Field(strict=True, pattern=NAME_PATTERN.pattern)]
FLAG = StrictBool
SHARE = number(hi=1.0)
COUNT = number("int")


def plain_name(value: Any) -> bool:
    return isinstance(value, str) and NAME_PATTERN.match(value) is not None


# --------------------------------------------------------------------- one line

WORDS = {
    "int_type": "is not an integer", "float_type": "is not a number",
    "bool_type": "is not true or false", "list_type": "is not a JSON array",
    "dict_type": "is not a JSON object", "model_type": "is not a JSON object",
    "model_attributes_type": "is not a JSON object", "string_type": "is not a one-line name",
    "string_pattern_mismatch": "is not a one-line name",
}
"""A pydantic error kind -> how a message says it (then the value, :func:`shown`)."""


def shown(value: Any) -> str:
    """A value as a message shows it: a JSON kind for containers, a short repr otherwise."""
    text = repr(value)
    if len(text) <= 60:
        return text
    return f"a JSON {json_kind(value)}" if isinstance(value, dict | list) else text[:40] + "..."


def json_kind(value: Any) -> str:
    return {list: "array", dict: "object", str: "string", bool: "boolean",
            type(None): "null"}.get(type(value), "number")


def short(text: str, limit: int = 40) -> str:
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}..."


def dotted(loc: tuple) -> str:
    """A place in a record, as messages name it: ``test.test1.per_class``, ``x[3]``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def one_line(error: ValidationError, where: str, field: Callable[[tuple], str] = dotted,
             words: dict[str, str] | None = None) -> UserInputError:
    """One of ``error``'s mistakes as one line: ``<where>: <field> <what>``, ``field`` naming
    its place (dotted keys by default) and ``words`` overriding :data:`WORDS`. An unknown key
    is named before a wrong value, and a wrong value before a missing key (min keeps
    pydantic's order within each)."""
    errors = error.errors(include_url=False)
    # as a reader names them: an unknown key first, then a wrong value, a missing key last
    first = min(errors, key=lambda e: {"extra_forbidden": 0, "missing": 2}.get(e["type"], 1))
    kind, loc, value = first["type"], tuple(first["loc"]), first.get("input")
    words = WORDS | (words or {})
    if loc and loc[-1] == "[key]":  # a mapping's key (pydantic places it after the key)
        return UserInputError(f"{where}: {field(loc[:-2]) or 'the file'} has a key that is not "
                              f"a plain name: {shown(loc[-2])}")
    if kind == "extra_forbidden":
        if not plain_name(loc[-1]):
            return UserInputError(f"{where}: {field(loc[:-1]) or 'the file'} has a key that is "
                                  f"not a plain name: {shown(loc[-1])}")
        return UserInputError(f"{where}: unknown key {field(loc)} (not one `sdagger run` "
                              "writes)")
    if kind == "missing":
        return UserInputError(f"{where}: no key {field(loc)}")
    place = field(loc) or "the file"
    if kind == "outside":
        return UserInputError(f"{where}: {place} is {shown(value)}, "
                              f"{first['msg']}")
    if kind == "finite_number":
        return UserInputError(f"{where}: {place} is not a finite number: {value!r}")
    if kind in ("int_type", "float_type") and value is None:
        return UserInputError(f"{where}: {place} is null, expected a number")
    if kind == "own_words":  # a check of this package's, in its own words (PydanticCustomError)
        return UserInputError(f"{where}: {place} {first['msg']}")
    if kind in words:
        return UserInputError(f"{where}: {place} {words[kind]}: {shown(value)}")
    return UserInputError(f"{where}: {place}: {first['msg']}")  # a kind this module never makes


@cache
def _adapter(kind: Any) -> TypeAdapter:
    return TypeAdapter(kind)


def check(kind: Any, value: Any, key: str, where: str, words: dict[str, str] | None = None
          ) -> None:
    """``value`` is of ``kind`` (:func:`number`, :data:`NAME`...); else one UserInputError
    line naming ``key`` (:func:`one_line`)."""
    try:
        _adapter(kind).validate_python(value)
    except ValidationError as error:
        raise one_line(error, where, lambda loc: dotted((key, *loc)), words) from None
