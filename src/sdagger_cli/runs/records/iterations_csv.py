"""iterations.csv on disk (runs.records): written atomically from checked rows, read back
and checked before anything uses it."""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path
from typing import Any

from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_text
from sdagger_cli.runs.records.checks import RecordInvalid, _read_record, short
from sdagger_cli.runs.records.row_rules import check_rows
from sdagger_cli.runs.records.rows import (
    COLUMN_KINDS,
    EXTRA_COLUMN,
    REQUIRED_COLUMNS,
    IterationRow,
    _cell,
    columns,
)


def write_iterations(path: Path, rows: list[IterationRow]) -> None:
    """iterations.csv, atomically: the header of :func:`columns`, one line per row; rows the
    schema refuses (:func:`check_rows`) are never written."""
    try:
        check_rows(rows, lambda i: f"{path} row {i}")
    except UserInputError as error:
        raise RecordInvalid(str(error)) from None
    buffer = io.StringIO()
    header = columns(rows)
    writer = csv.DictWriter(buffer, fieldnames=header, lineterminator="\n", restval="")
    writer.writeheader()
    for row in rows:
        writer.writerow({column: _cell(value, *COLUMN_KINDS.get(column, ("", None)))
                         for column, value in row.flat().items()})
    atomic_write_text(path, buffer.getvalue())


INTEGER = re.compile(r"^-?[0-9]+$")


def _parse_extra(text: str, column: str, where: str) -> Any:
    """A cell of an algorithm's own column: empty (None), an integer, a number, or text."""
    text = text.strip()
    if text == "":
        return None
    if INTEGER.match(text):
        return int(text)
    try:
        value = float(text)
    except ValueError:
        return text
    if not math.isfinite(value):
        raise UserInputError(f"{where}: column {column!r} is not a finite number: "
                             f"{short(text)}")
    return value


def _parse(text: str, column: str, where: str) -> Any:
    if column not in COLUMN_KINDS:
        return _parse_extra(text, column, where)
    kind, _ = COLUMN_KINDS[column]
    text = text.strip()
    if kind == "str":
        return text
    if text == "":
        if column in REQUIRED_COLUMNS:
            raise UserInputError(f"{where}: column {column!r} is empty")
        return None
    try:
        value = float(text)
    except ValueError:
        raise UserInputError(
            f"{where}: column {column!r} is not a number: {short(text)}"
        ) from None
    if not math.isfinite(value):  # the writer writes an undefined value empty, never nan
        raise UserInputError(f"{where}: column {column!r} is not a finite number: "
                             f"{short(text)}")
    if kind in ("int", "bool"):
        if value != int(value):
            raise UserInputError(f"{where}: column {column!r} is not an integer: {short(text)}")
        if kind == "bool" and value not in (0, 1):
            raise UserInputError(f"{where}: column {column!r} is not 0 or 1: {short(text)}")
        return bool(value) if kind == "bool" else int(value)
    return value


def read_iterations(path: Path) -> list[IterationRow]:
    """The rows of an iterations.csv, checked against the schema (:func:`check_rows`); each
    mistake is one UserInputError line naming the file, the line and the column. A column of
    :func:`columns` the file lacks (an older runner's) reads as None; any other is refused."""
    path = Path(path)
    text = _read_record(path, "a text CSV file")
    rows: list[IterationRow] = []
    lines: list[int] = []
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if not reader.fieldnames:
            raise UserInputError(f"{path}: empty CSV, expected a header row")
        header = [name.strip() for name in reader.fieldnames]
        reader.fieldnames = header
        absent = [name for name in REQUIRED_COLUMNS if name not in header]
        if absent:
            raise UserInputError(f"{path}: no column {', '.join(absent)} in the header")
        twice = next((name for i, name in enumerate(header) if name in header[:i]), None)
        if twice is not None:
            raise UserInputError(f"{path}: column {short(twice)} appears twice in the header")
        unknown = next((name for name in header if name not in COLUMN_KINDS
                        and not EXTRA_COLUMN.match(name)), None)
        if unknown is not None:
            raise UserInputError(f"{path}: unknown column {short(unknown)} in the header (not "
                                 "one `sdagger run` writes, nor an algorithm's "
                                 "takeovers_<rule> or plan_<key>)")
        for record in reader:
            where = f"{path} line {reader.line_num}"
            if None in record or any(value is None for value in record.values()):
                raise UserInputError(f"{where}: wrong number of fields")
            row = IterationRow.from_flat({c: _parse(record[c], c, where) for c in header})
            if any(earlier.iteration == row.iteration for earlier in rows):
                raise UserInputError(f"{where}: iteration {row.iteration} appears twice")
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as error:
        raise UserInputError(f"{path}: not a valid CSV file ({error})") from None
    if not rows:
        raise UserInputError(f"{path}: no iteration rows")
    order = sorted(range(len(rows)), key=lambda i: rows[i].iteration)
    rows, lines = [rows[i] for i in order], [lines[i] for i in order]
    gap = next((i for i, row in enumerate(rows) if row.iteration != i), None)
    if gap is not None:  # the runner writes rows 0, 1, ..., N; row i is iteration i's commit
        listed = ", ".join(str(r.iteration) for r in rows[:6]) + (", ..." if len(rows) > 6
                                                                  else "")
        raise UserInputError(f"{path}: no row for iteration {gap} (rows must be iterations "
                             f"0, 1, ..., N; got {listed})")
    if order != sorted(order):
        first = next(i for i, k in enumerate(order) if k != i)
        raise UserInputError(f"{path} line {lines[first]}: iteration {rows[first].iteration} "
                             "is out of order (the runner writes rows 0, 1, ..., N in order)")
    check_rows(rows, lambda i: f"{path} line {lines[i]}")
    return rows


def rows_frame(rows: list[IterationRow], missing_text: Any = math.nan):
    """The rows as a pandas DataFrame, one column per CSV column: numbers (bools and ints too)
    as floats, NaN where undefined; text columns (kind str, or an algorithm's own column that
    holds a string) as objects, ``missing_text`` where undefined. Built column by column from
    the values, in one construction (assigning ~100 converted columns to a frame took 10x as
    long, and every report builds a frame per run)."""
    import numpy as np
    import pandas as pd

    header = columns(rows)
    flat = [row.flat() for row in rows]
    text = {c for c, (kind, _) in COLUMN_KINDS.items() if kind == "str"}
    text |= {c for c in header if c not in COLUMN_KINDS and any(
        isinstance(row.extra.get(c), str) for row in rows)}
    data = {}
    for column in header:
        values = [row.get(column) for row in flat]
        data[column] = (pd.Series([missing_text if v is None else v for v in values],
                                  dtype=object)  # object: pandas would infer its str dtype
                        if column in text else np.array(values, dtype=float))  # None: NaN
    return pd.DataFrame(data, columns=header)
