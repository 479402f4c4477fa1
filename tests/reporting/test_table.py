"""The table writers: the exact Markdown, CSV and LaTeX layouts of one small table."""

from __future__ import annotations

import pytest
import torch

from t4m.reporting import Cell, Table, format_percent, markdown_table, render

TABLE = Table(
    "Table 9: a_b",
    ["Method", "mIoU", "Change"],
    [False, True, True],
    [
        ["SMNet †", Cell(36.771, 36.77), Cell(-12.34, None, 1, signed=True)],
        ["x|y", Cell(None, 40.0), Cell(None, None)],
    ],
    ["a note"],
)


def test_markdown_layout() -> None:
    assert render(TABLE, "md") == "\n".join(
        [
            "**Table 9: a_b**",
            "",
            "| Method  |          mIoU | Change |",
            "| ------- | ------------: | -----: |",
            "| SMNet † | 36.77 (36.77) | -12.3% |",
            "| x\\|y    |     — (40.00) |      — |",
            "",
            "a note",
        ]
    )


def test_csv_gives_paper_values_their_own_column() -> None:
    assert render(TABLE, "csv") == "Method,mIoU,mIoU (paper),Change\nSMNet †,36.77,36.77,-12.3%\nx|y,,40.00,"


def test_latex_layout() -> None:
    assert render(TABLE, "latex").splitlines() == [
        r"\begin{table}[t]",
        r"\centering",
        r"\caption{Table 9: a\_b}",
        r"\begin{tabular}{lrr}",
        r"\toprule",
        r"Method & mIoU & Change \\",
        r"\midrule",
        r"SMNet \dag{} & 36.77 {\small(36.77)} & -12.3\% \\",
        r"x|y & -- {\small(40.00)} & -- \\",
        r"\bottomrule",
        r"\end{tabular}",
        r"\end{table}",
        "% a note",
    ]


def test_extra_tables_follow_and_bad_format_is_refused() -> None:
    two = Table("", ["a"], [False], [["1"]], extra=[Table("", ["b"], [False], [["2"]])])
    assert render(two, "csv") == "a\n1\n\nb\n2"
    with pytest.raises(ValueError, match="format must be one of"):
        render(two, "html")


def test_markdown_table_checks_row_lengths() -> None:
    assert (
        markdown_table(["a", "b"], [["1", "22"]], align="lr") == "| a   |   b |\n| --- | --: |\n| 1   |  22 |"
    )
    with pytest.raises(ValueError, match="row 0 has 1 cells but there are 2 headers"):
        markdown_table(["a", "b"], [["1"]])


def test_format_percent() -> None:
    assert [format_percent(v) for v in (0.1234, None, float("nan"), torch.tensor(0.5))] == [
        "12.34",
        "—",
        "—",
        "50.00",
    ]
