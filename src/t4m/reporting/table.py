"""The table model (text and value cells, title, notes) and its three writers: Markdown, CSV and LaTeX.

Every table t4m prints or saves is written here, so one layout holds for ``t4m-tables``, ``t4m-eval`` and
the training summary. Markdown and LaTeX put the paper's value in brackets beside a measured one; CSV gives
the paper's values a column of their own.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from torch import Tensor

__all__ = [
    "FORMATS",
    "MISSING",
    "Cell",
    "Table",
    "format_percent",
    "latex_escape",
    "markdown_table",
    "render",
]

FORMATS: tuple[str, ...] = ("md", "csv", "latex")
"""Output formats of :func:`render`."""
MISSING: str = "—"
"""Cell text of a value that is NaN or absent."""


def format_percent(value: float | Tensor | None) -> str:
    """A fraction as a percentage with 2 decimals (0.1234 -> "12.34"); NaN or None -> :data:`MISSING`."""
    if value is None:
        return MISSING
    value = float(value)
    return MISSING if math.isnan(value) else f"{100.0 * value:.2f}"


@dataclass
class Cell:
    """A measured value beside the paper's, in display units (percent for percent metrics).

    Attributes:
        measured: this run's value, or None.
        paper: the paper's value, or None.
        decimals: digits after the point.
        signed: show a sign and a per-cent sign (the Change row).
    """

    measured: float | None
    paper: float | None
    decimals: int = 2
    signed: bool = False

    def text(self, value: float | None) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return MISSING
        return f"{value:+.{self.decimals}f}%" if self.signed else f"{value:.{self.decimals}f}"


@dataclass
class Table:
    """A table to render: text columns and :class:`Cell` columns (right-aligned), then notes and the
    tables printed after it."""

    title: str
    headers: list[str]
    metric_columns: list[bool]
    rows: list[list[str | Cell]]
    notes: list[str] = field(default_factory=list)
    extra: list[Table] = field(default_factory=list)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[str]], align: Sequence[str] = ()) -> str:
    """A Markdown (GitHub) table with padded columns.

    Args:
        headers: column titles.
        rows: cell texts, one sequence per row, as long as ``headers``.
        align: per column "l" or "r" (default "l"); numeric columns read best right-aligned.
    """
    align = list(align) + ["l"] * (len(headers) - len(align))
    for i, row in enumerate(rows):
        if len(row) != len(headers):
            raise ValueError(f"row {i} has {len(row)} cells but there are {len(headers)} headers.")
    cells = [[str(cell).replace("|", "\\|") for cell in row] for row in [headers, *rows]]
    widths = [max(3, *(len(row[j]) for row in cells)) for j in range(len(headers))]

    def line(row: Sequence[str]) -> str:
        columns = zip(row, widths, align, strict=True)
        padded = [cell.rjust(w) if a == "r" else cell.ljust(w) for cell, w, a in columns]
        return "| " + " | ".join(padded) + " |"

    rule = ["-" * (w - 1) + ":" if a == "r" else "-" * w for w, a in zip(widths, align, strict=True)]
    return "\n".join([line(cells[0]), "| " + " | ".join(rule) + " |", *(line(row) for row in cells[1:])])


def _md(table: Table) -> str:
    cells = [
        [
            cell.text(cell.measured) + ("" if cell.paper is None else f" ({cell.text(cell.paper)})")
            if isinstance(cell, Cell)
            else cell
            for cell in row
        ]
        for row in table.rows
    ]
    align = ["r" if metric else "l" for metric in table.metric_columns]
    parts = [f"**{table.title}**"] if table.title else []
    parts.append(markdown_table(table.headers, cells, align))
    parts += table.notes
    return "\n\n".join(parts)


def _csv(table: Table) -> str:
    """CSV: a metric column with any paper value gets a "(paper)" twin column holding them."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    twins = [
        metric and any(isinstance(row[i], Cell) and row[i].paper is not None for row in table.rows)
        for i, metric in enumerate(table.metric_columns)
    ]
    header: list[str] = []
    for name, twin in zip(table.headers, twins, strict=True):
        header += [name, f"{name} (paper)"] if twin else [name]
    writer.writerow(header)
    for row in table.rows:
        line: list[str] = []
        for cell, twin in zip(row, twins, strict=True):
            if isinstance(cell, Cell):
                line.append("" if cell.measured is None else cell.text(cell.measured))
                paper = "" if cell.paper is None else cell.text(cell.paper)
            else:
                line.append(cell)
                paper = ""
            line += [paper] if twin else []
        writer.writerow(line)
    return out.getvalue().rstrip("\n")


_LATEX_TEXT = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "→": r"$\rightarrow$",
    "†": r"\dag{}",
    "—": "--",
    **{chr(0x2460 + i): f"({i + 1})" for i in range(9)},
}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped (arrows, daggers, circled digits spelt out)."""
    return "".join(_LATEX_TEXT.get(ch, ch) for ch in text)


def _latex(table: Table) -> str:
    spec = "".join("r" if metric else "l" for metric in table.metric_columns)
    lines = [r"\begin{table}[t]", r"\centering"]
    if table.title:
        lines.append(rf"\caption{{{latex_escape(table.title)}}}")
    lines += [
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
        " & ".join(latex_escape(h) for h in table.headers) + r" \\",
        r"\midrule",
    ]
    for row in table.rows:
        cells = [
            cell.text(cell.measured).replace("%", r"\%").replace(MISSING, "--")
            + (
                ""
                if cell.paper is None
                else rf" {{\small({cell.text(cell.paper).replace('%', chr(92) + '%')})}}"
            )
            if isinstance(cell, Cell)
            else latex_escape(cell)
            for cell in row
        ]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    lines += [f"% {note}" for note in table.notes]
    return "\n".join(lines)


def render(table: Table, fmt: str = "md") -> str:
    """``table`` (and its extra tables) as Markdown (``md``), CSV (``csv``) or LaTeX (``latex``)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    writer = {"md": _md, "csv": _csv, "latex": _latex}[fmt]
    return "\n\n".join(writer(t) for t in [table, *table.extra])
