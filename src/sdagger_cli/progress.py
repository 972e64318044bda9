"""Progress: a bar on a terminal, plain lines in logs.

:func:`progress_bar` gives a tqdm bar when stderr is a terminal. Anywhere else (CI, ``nohup``,
a log file) it gives :class:`PlainProgress`, which writes one plain line per tenth of the work
(so one per item for 10 items or fewer) and one whenever its status text changes, never a
carriage return.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

from sdagger_cli.errors import escaped


def on_terminal(stream: TextIO | None = None) -> bool:
    stream = sys.stderr if stream is None else stream
    return bool(getattr(stream, "isatty", lambda: False)())


class PlainProgress:
    """The part of tqdm's interface this package uses, as plain lines on ``stream``."""

    def __init__(self, iterable: Iterable | None = None, total: int | None = None,
                 desc: str = "", initial: int = 0, unit: str = "it", disable: bool = False,
                 stream: TextIO | None = None):
        self.iterable = iterable
        self.total = total if total is not None else _length(iterable)
        self.desc, self.unit, self.n = desc, unit, initial
        self.disable = disable
        self.stream = stream
        self.postfix = ""
        self._tenth = self._tenths()
        self._lock = threading.Lock()

    def _tenths(self) -> int:
        return self.n * 10 // self.total if self.total else self.n

    def _line(self) -> None:
        if self.disable:
            return
        total = f"/{self.total}" if self.total is not None else ""
        status = f"  {self.postfix}" if self.postfix else ""
        stream = self.stream or sys.stderr
        print(f"{self.desc}: {self.n}{total} {self.unit}{status}", file=stream, flush=True)

    def __iter__(self) -> Iterator:
        for item in self.iterable or ():
            yield item
            self.update()

    def update(self, n: int = 1) -> None:
        with self._lock:
            self.n += n
            tenth = self._tenths()
            if tenth != self._tenth or self.n == self.total:
                self._tenth = tenth
                self._line()

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        with self._lock:
            if text != self.postfix:
                self.postfix = text
                self._line()

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True,
                    **values: Any) -> None:
        items = {**(ordered_dict or {}), **values}
        self.set_postfix_str(", ".join(f"{k}={v}" for k, v in items.items()))

    def write(self, text: str) -> None:
        if not self.disable:
            print(text, file=self.stream or sys.stderr, flush=True)

    def close(self) -> None:
        pass

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _length(iterable) -> int | None:
    try:
        return len(iterable)
    except TypeError:
        return None


def progress_bar(iterable: Iterable | None = None, **options):
    """tqdm(iterable, **options) on a terminal, else :class:`PlainProgress` (module docstring).
    Options: total, desc, initial, unit, disable; ``desc`` is printed escaped (it may hold a
    track's name)."""
    if options.get("desc") is not None:
        options["desc"] = escaped(options["desc"])
    if on_terminal():
        from tqdm import tqdm

        return tqdm(iterable, **options)
    return PlainProgress(iterable, **options)
