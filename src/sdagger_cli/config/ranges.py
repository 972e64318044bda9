"""The ranges every numeric config field is declared with (:func:`ranged`) and the one check
of them (:func:`check_ranges`), shared by the config groups (config.schema, config.world)
and the algorithms' ``Params``. Every failure is one UserInputError line naming the field."""

from __future__ import annotations

import math
from copy import deepcopy
from dataclasses import dataclass, field, fields

from sdagger_cli.errors import UserInputError


@dataclass(frozen=True)
class Range:
    """The interval a numeric field (or each number of a list field) must lie in; ``lo_open``
    and ``hi_open`` exclude the end."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False

    def holds(self, value: float) -> bool:
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def __str__(self) -> str:
        def show(end: float) -> str:
            return str(int(end)) if float(end).is_integer() else f"{end:g}"

        return (f"{'(' if self.lo_open else '['}{show(self.lo)}, {show(self.hi)}"
                f"{')' if self.hi_open else ']'}")


def ranged(default, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False,
           length: tuple[int, int] | None = None):
    """A dataclass field whose value (for a list: each number in it, at any depth) must lie in
    [lo, hi] (an end excluded by ``lo_open``/``hi_open``), and, for a list, whose length lies
    in ``length``. :func:`check_ranges` enforces it; every numeric field is declared so
    (tests/test_config.py checks)."""
    metadata = {"range": Range(lo, hi, lo_open, hi_open), "length": length}
    if isinstance(default, list):
        return field(default_factory=lambda: deepcopy(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def _check_number(key: str, value, bounds: Range, integer: bool) -> None:
    kind = "an integer" if integer else "a number"
    number = isinstance(value, int if integer else int | float) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and bounds.holds(value)):
        raise UserInputError(f"config: {key} must be {kind} in {bounds}, got {value!r}")


def _check_value(key: str, value, bounds: Range, integer: bool,
                 length: tuple[int, int] | None) -> None:
    if isinstance(value, list | tuple):
        if length is not None and not length[0] <= len(value) <= length[1]:
            raise UserInputError(f"config: {key} must hold {length[0]} to {length[1]} "
                                 f"entries, got {len(value)}")
        for k, item in enumerate(value):
            _check_value(f"{key}[{k}]", item, bounds, integer, None)
        return
    _check_number(key, value, bounds, integer)


def check_ranges(group: str, obj) -> None:
    """Every field of the dataclass ``obj`` declared with :func:`ranged` lies in its range
    (finite, not a bool, an integer where the field is one); ``None`` passes where the field
    allows it. A list of names holds names only (no nested list). One UserInputError line
    naming ``group.field`` otherwise."""
    for item in fields(obj):
        bounds = item.metadata.get("range")
        if str(item.type) == "list[str]":
            names = getattr(obj, item.name)
            odd = next((name for name in names if not isinstance(name, str)), None)
            if odd is not None:
                raise UserInputError(f"config: {group}.{item.name} must be a list of names, "
                                     f"got {odd!r} in it")
        if bounds is None:
            continue
        value = getattr(obj, item.name)
        if value is None and "None" in str(item.type):
            continue
        integer = "int" in str(item.type) and "float" not in str(item.type)
        key = f"{group}.{item.name}" if group else item.name
        _check_value(key, value, bounds, integer, item.metadata["length"])


def unique(key: str, names) -> None:
    """A list whose entries key a record (a test track's row of summary.json) holds each once."""
    seen = [name for k, name in enumerate(names) if name in names[:k]]
    if seen:
        raise UserInputError(f"config: {key} lists {seen[0]!r} twice, got {list(names)}")


def check_choice(key: str, value, choices) -> None:
    """A field that names one of ``choices`` (``train.precision``, ``algo.detector``, ...):
    one UserInputError line naming ``key`` and the choices otherwise."""
    if value not in choices:
        raise UserInputError(f"config: {key} must be one of {', '.join(choices)}, got "
                             f"{value!r}")
