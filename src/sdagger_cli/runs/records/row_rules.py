"""The rules of iterations.csv's rows (runs.records): each column's kind and range, what an
algorithm's own column may hold, and the rules within a row and between the rows of one run
(:func:`check_rows`), over :class:`~sdagger_cli.runs.records.rows.IterationRow`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from pydantic import AfterValidator, ConfigDict, Field, StrictBool, ValidationError, create_model
from pydantic_core import PydanticCustomError

from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.runs.records.checks import (
    MAX_COUNT,
    check,
    dotted,
    number,
    one_line,
    plain_name,
    shown,
)
from sdagger_cli.runs.records.rows import (
    COLUMNS,
    EXTRA_COLUMN,
    REQUIRED_COLUMNS,
    TAKEOVER_PREFIX,
    IterationRow,
)


def _class_list(value: str) -> str:
    unknown = [name for name in value.split(";") if value and name not in CLASS_NAMES]
    if unknown:
        raise PydanticCustomError("own_words", "holds {name}, not a class name ({names}, "
                                  "';'-joined)", {"name": shown(unknown[0]),
                                                  "names": ", ".join(CLASS_NAMES)})
    return value


CLASS_LIST = Annotated[str, Field(strict=True), AfterValidator(_class_list)]
"""A text column (:data:`CLASS_LISTS`): ';'-joined class names, or empty."""


def _column_kind(column: str, meta: dict[str, Any]) -> Any:
    if meta["kind"] == "str":
        return CLASS_LIST | None
    if meta["kind"] == "bool":
        return StrictBool | None
    return number(meta["kind"], meta["lo"], meta["hi"], null=column not in REQUIRED_COLUMNS)


RowValues = create_model("RowValues", __config__=ConfigDict(strict=True, extra="allow"),
                         **{column: (_column_kind(column, meta), None)
                            for column, meta in COLUMNS.items()})
"""Every fixed column's kind and range (:class:`IterationRow`'s field metadata), as a strict
pydantic model of a row's flat form; an algorithm's own columns pass through to
:func:`check_extra`."""
ROW_WORDS = {"bool_type": "is not 0 or 1", "string_type": "is not text"}


def _column(loc: tuple) -> str:
    return f"column {loc[0]!r}" + dotted(loc[1:])


def check_extra(column: str, value: Any, where: str) -> None:
    """A column an algorithm declares (module docstring): its name, and a value that is None,
    an integer (a take-over count: in [0, MAX_COUNT]), a finite number or one-line text."""
    if not isinstance(column, str) or not EXTRA_COLUMN.match(column):
        raise UserInputError(f"{where}: unknown column {shown(column)} (not one `sdagger run` "
                             f"writes, nor an algorithm's takeovers_<rule> or plan_<key>)")
    if value is None:
        return
    key = f"column {column!r}"
    if column.startswith((TAKEOVER_PREFIX, "budget_filled")):
        check(number("int"), value, key, where)
    elif isinstance(value, str):
        if not plain_name(value):
            raise UserInputError(f"{where}: {key} is not one-line text: {shown(value)}")
    else:
        check(EXTRA_NUMBER, value, key, where)


EXTRA_NUMBER = number(lo=-MAX_COUNT, hi=MAX_COUNT)
"""A number in an algorithm's own column."""


def _check_values(row: IterationRow, where: str) -> None:
    """Every column of one row: its kind, range and finiteness (None: undefined)."""
    flat = row.flat()
    try:
        RowValues.model_validate(flat)
    except ValidationError as error:
        raise one_line(error, where, _column, ROW_WORDS) from None
    for column, value in flat.items():
        if column not in COLUMNS:
            check_extra(column, value, where)


def _close(a: float, b: float, digits: int) -> bool:
    """Equal up to rounding to ``digits`` (the file's precision)."""
    return abs(a - b) <= 0.5 * 10.0 ** -digits + 1e-9


def _check_row(row: IterationRow, where: str) -> None:
    """One row: its values, and the rules between its columns."""
    _check_values(row, where)
    for prefix, counts in (("queries_", row.queries_by_class),
                           ("queries_true_", row.queries_true)):
        known = [v for v in counts.values() if v is not None]
        if known and len(known) != len(counts):
            empty = next(name for name, v in counts.items() if v is None)
            raise UserInputError(f"{where}: column {prefix + empty!r} is empty but other "
                                 f"{prefix}<class> columns are not")
        if known and sum(known) != row.queries:
            raise UserInputError(f"{where}: columns {prefix}<class> sum to {sum(known)}, but "
                                 f"column 'queries' is {row.queries}")
    if row.iteration == 0:
        for column in ("queries", "expert_calls", "handovers", "rollout_steps",
                       "rollout_offroad_events"):
            if row.value(column):
                raise UserInputError(f"{where}: column {column!r} is {row.value(column)} in "
                                     "row 0 (the initial learner: no aggregation round)")
        if row.capped:
            raise UserInputError(f"{where}: column 'capped' is 1 in row 0 (the initial "
                                 "learner: no aggregation round)")
    steps = row.rollout_steps
    for column in ("handovers", "rollout_offroad_events"):
        value = row.value(column)
        if value is not None and steps is not None and value > steps:
            raise UserInputError(f"{where}: column {column!r} is {value}, more than the "
                                 f"round's rollout_steps ({steps})")
    for column, value, digits in (
            ("query_unsafe_share", None if row.queries_true["safe"] is None or not row.queries
             else 1 - row.queries_true["safe"] / row.queries, 6),
            ("steps_per_query", None if steps is None or not row.queries
             else steps / row.queries, 3)):
        recorded = row.value(column)
        if row.queries == 0 and recorded is not None:
            raise UserInputError(f"{where}: column {column!r} is {recorded} in a round "
                                 "without queries (undefined: empty)")
        if recorded is not None and value is not None and not _close(recorded, value, digits):
            raise UserInputError(f"{where}: column {column!r} is {recorded}, but the row's "
                                 f"counts give {round(value, digits)}")


def check_rows(rows: list[IterationRow], where: Callable[[int], str]) -> None:
    """Rows 0, 1, ..., N in order, each valid (:func:`_check_row`), |D_i| never shrinking;
    ``where(i)`` names row i in a message (the file and its line)."""
    if not rows:
        raise UserInputError(f"{where(0).rsplit(' line ', 1)[0]}: no iteration rows")
    for i, row in enumerate(rows):
        if row.iteration != i:
            raise UserInputError(f"{where(i)}: iteration {row.iteration} where iteration {i} "
                                 "belongs (rows must be iterations 0, 1, ..., N in order)")
        _check_row(row, where(i))
        before = rows[i - 1].dataset_size if i else None
        if before is not None and row.dataset_size is not None and row.dataset_size < before:
            raise UserInputError(f"{where(i)}: column 'dataset_size' is {row.dataset_size}, "
                                 f"less than the row before ({before}): D_i only grows")
