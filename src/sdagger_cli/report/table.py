"""A report table: two pandas DataFrames of text cells, rendered by pandas.

``shown`` is what a reader sees (markdown, LaTeX): human headers, bold cells per ``bold``;
``data`` is the CSV: stable machine column names, the same numbers at the same precision,
plus whatever is only worth a column in a spreadsheet. Empty cells are undefined numbers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

# pdflatex's utf8 input knows neither of these; '±' would pass, '$\pm$' is what papers write.
_TEX_SYMBOLS = {"±": r"$\pm$", "β": r"$\beta$", "π": r"$\pi$", "ℓ": r"$\ell$"}


def frame(header: list[str], rows: list[list[str]]) -> pd.DataFrame:
    """Text cells under ``header`` (object dtype: pandas neither parses nor pads them)."""
    return pd.DataFrame(rows, columns=header, dtype=object)


@dataclass
class Table:
    name: str
    title: str
    notes: list[str]
    shown: pd.DataFrame
    data: pd.DataFrame
    bold: np.ndarray | None = None
    """Booleans of ``shown``'s shape: the cells printed in bold (md, tex)."""
    rules: set[int] = field(default_factory=set)
    """Rows of ``shown`` with a horizontal rule above them (tex)."""

    def _bold(self) -> np.ndarray:
        bold = np.zeros(self.shown.shape, bool) if self.bold is None else self.bold
        return bold & (self.shown.to_numpy() != "")

    def markdown(self, heading: str = "#") -> str:
        """The title under ``heading``, each note a paragraph (a WARNING stands apart), the
        table."""
        lines = [f"{heading} {self.title}", ""]
        for note in self.notes:
            lines += [note, ""]
        return "\n".join(lines) + "\n" + self.pipe_table()

    def pipe_table(self) -> str:
        """``shown`` as a markdown pipe table, bold cells marked."""
        shown = self.shown.where(~self._bold(), "**" + self.shown + "**")
        align = ["left"] + ["right"] * (shown.shape[1] - 1)
        return shown.to_markdown(index=False, disable_numparse=True, colalign=align) + "\n"

    def csv(self) -> str:
        return self.data.to_csv(index=False, lineterminator="\n")

    def latex(self) -> str:
        bold = self._bold()
        styler = (self.shown.style.hide(axis="index").format(escape="latex")
                  .format_index(escape="latex", axis=1)
                  .apply(lambda _: np.where(bold, "textbf:--rwrap;", ""), axis=None))
        tex = styler.to_latex(column_format="l" + "c" * (self.shown.shape[1] - 1),
                              hrules=True)
        lines = tex.replace("\\toprule", "\\hline\\hline").replace(
            "\\bottomrule", "\\hline").replace("\\midrule", "\\hline").splitlines()
        first = lines.index("\\hline", 2) + 1  # the rule under the header
        for row in sorted(self.rules, reverse=True):
            lines.insert(first + row, "\\hline")
        body = _tex_symbols("\n".join(lines))
        return "\n".join([f"% {self.title}", *(f"% {note}" for note in self.notes), body]) + "\n"


def _tex_symbols(text: str) -> str:
    """π0 -> $\\pi_{0}$, ± -> $\\pm$ and so on, in already escaped LaTeX."""
    text = re.sub(r"π(\d+)", r"$\\pi_{\1}$", text)
    return "".join(_TEX_SYMBOLS.get(char, char) for char in text)
