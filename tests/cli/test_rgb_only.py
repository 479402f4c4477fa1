"""``experiment=rgb_only`` as a user runs it: the three rows trained and tested on the procedural world with
``debug=smoke``, then ``t4m-tables`` prints mIoU for every row and the depth error of the predicted-depth
row."""

from __future__ import annotations

import json
from pathlib import Path

from t4m.cli.tables import main as tables
from tests.cli.test_paper_experiments import NO_CHECKPOINT, NUMBER, measured, sweep, table_rows
from tests.conftest import TINY_SIZES


def test_rgb_only_table(tiny_world: Path, tmp_path: Path, capsys) -> None:
    folder = sweep(
        "rgb_only",
        tiny_world,
        tmp_path,
        "data=synthetic_tiny",
        f"data.num_train={TINY_SIZES['train']}",
        f"data.num_val={TINY_SIZES['val']}",
        "callbacks.map_snapshot=null",
        *NO_CHECKPOINT,
    )
    jobs = sorted(p for p in folder.iterdir() if p.is_dir())
    metrics = [json.loads((job / "metrics.json").read_text()) for job in jobs]
    assert [m["test/miou"] >= 0 for m in metrics] == [True] * 3
    assert ["test/depth_mae" in m for m in metrics] == [False, False, True]

    assert tables([str(folder)]) == 0
    out = capsys.readouterr().out
    body = table_rows(out)
    assert [row[:2] for row in body] == [
        ["sensor", "max-height (paper)"],
        ["sensor", "soft"],
        ["predicted from RGB", "soft"],
    ]
    assert all(NUMBER.match(measured(row[3])) for row in body), body  # mIoU
    assert NUMBER.match(body[2][4]) and NUMBER.match(body[2][5]) and body[0][4] == "—", body
    assert "Mapping from RGB alone" in out and "the paper's value" not in out  # no paper rows
