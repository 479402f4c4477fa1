"""Tables of runs built from plain records."""

from __future__ import annotations

from t4m.reporting import records_table, render


def table_lines(text: str) -> list[list[str]]:
    return [
        [cell.strip() for cell in line.strip().strip("|").split("|")] for line in text.strip().splitlines()
    ]


def test_records_table_is_reusable() -> None:
    rows = [{"memory": "gru", "miou": 0.31234, "params": 27.5}, {"memory": "bam|x", "miou": float("nan")}]
    text = render(
        records_table(rows, ["memory", "params", "miou"], headers={"params": "Params (M)"}, percent=["miou"])
    )
    assert table_lines(text) == [
        ["memory", "Params (M)", "mIoU"],
        ["------", "----------", "----:"],
        ["gru", "27.5", "31.23"],
        ["bam\\", "x", "—", "—"],  # the pipe is escaped in the Markdown source
    ]
