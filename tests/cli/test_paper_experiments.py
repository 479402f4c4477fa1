"""The paper-table experiments end to end as a user runs them: ``t4m-train -m experiment=<table> debug=smoke``
on the Matterport3D-like fixture, then ``t4m-tables`` on the sweep folder (every row with numbers)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from t4m.cli.tables import main as tables

NUMBER = re.compile(r"^[+-]?\d+\.\d+%?$")
SMALL_BACKBONE = "model/encoder=mit_b0"
NO_CHECKPOINT = ("callbacks.last_checkpoint=null", "+trainer.enable_checkpointing=false")


def sweep(experiment: str, root: Path, out: Path, *overrides: str) -> Path:
    """Run ``t4m-train -m experiment=... debug=smoke`` on the fixture at ``root``; return the sweep folder."""
    folder = out / experiment
    cmd = [
        sys.executable,
        "-m",
        "t4m.cli.train",
        "-m",
        f"experiment={experiment}",
        "debug=smoke",
        f"data.root={root}",
        f"paths.data_dir={out / 'data'}",  # the Replica stand-in of debug=smoke is written there
        f"paths.log_dir={out / 'logs'}",
        f"paths.cache_dir={out / 'cache'}",
        f"hydra.sweep.dir={folder}",
        *overrides,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return folder


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the first Markdown table in ``text``, cells stripped."""
    lines = [line for line in text.splitlines() if line.startswith("|")]
    end = next((i for i in range(2, len(lines)) if lines[i].startswith("| Method ")), len(lines))
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:end]]


def measured(cell: str) -> str:
    """The measured part of a "t4m (paper)" cell."""
    return cell.split(" (")[0]


@pytest.fixture(scope="module")
def runs(mp3d_like: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    out = tmp_path_factory.mktemp("paper")
    # MiT-B0 keeps the checkpoints small and the test short (building every row's own backbone is tested
    # in tests/cli/test_configs.py); Table 2 reads Table 1's checkpoints, so it builds the same models
    table1 = sweep("table1_mp3d", mp3d_like, out, SMALL_BACKBONE)
    yield {
        "table1_mp3d": table1,
        "table2_replica": sweep("table2_replica", mp3d_like, out, SMALL_BACKBONE, f"weights_from={table1}"),
        # Tables 3 and 6 are read from metrics.json alone: no checkpoints (hundreds of MB on a CI disk)
        "table3_resources": sweep("table3_resources", mp3d_like, out, *NO_CHECKPOINT),
        # the nine rows differ in backbone, pre-training, frames and modality
        "table6_sources": sweep(
            "table6_sources", mp3d_like, out, SMALL_BACKBONE, "callbacks.map_snapshot=null", *NO_CHECKPOINT
        ),
    }
    shutil.rmtree(out)  # two dozen checkpoints of large backbones: gone before the rest of the suite runs


@pytest.mark.parametrize(
    ("experiment", "rows", "columns"),
    [
        ("table1_mp3d", 7, (1, 4)),  # Acc, mIoU of the seven rows (SMNet twice)
        ("table2_replica", 6, (1, 4)),
        ("table6_sources", 9, (5,)),  # mIoU
    ],
)
def test_every_row_has_numbers(runs, capsys, experiment: str, rows: int, columns: tuple[int, ...]) -> None:
    assert tables([str(runs[experiment])]) == 0
    body = table_rows(capsys.readouterr().out)
    assert len(body) == rows, body
    for row in body:
        assert all(NUMBER.match(measured(row[c])) for c in columns), row
        assert "(" in row[columns[0]]  # the paper's value beside


def test_table1_jobs_hold_whole_floor_test_numbers(runs) -> None:
    for job in sorted(p for p in runs["table1_mp3d"].iterdir() if p.is_dir()):
        metrics = json.loads((job / "metrics.json").read_text())
        assert {"test/acc", "test/miou", "test/mbf1", "test/mrecall", "test/mprecision"} <= set(metrics), job
        assert (job / "test" / "semmap").is_dir() and (job / "checkpoints" / "last.ckpt").exists()
    gt = json.loads((runs["table1_mp3d"] / "0" / "metrics.json").read_text())
    assert gt["test/acc"] > 0.9  # Seg. GT -> Proj. maps the fixture's floor almost exactly
    # the new pipelines' checkpoints hold plain hyper-parameters (jobs 0-4; 5 is Trans4MapTask)
    for job in range(5):
        checkpoint = torch.load(
            runs["table1_mp3d"] / str(job) / "checkpoints" / "last.ckpt", weights_only=True
        )
        assert checkpoint["state_dict"] is not None and checkpoint["t4m_config"]["table_row"]


def test_table2_tests_the_table1_checkpoints_on_the_replica_stand_in(runs) -> None:
    for job in sorted(p for p in runs["table2_replica"].iterdir() if p.is_dir()):
        metrics = json.loads((job / "metrics.json").read_text())
        assert "test/miou" in metrics and "miou" not in metrics  # tested only, not trained
        assert "resources/epochs" not in metrics


def test_table3_prints_change_and_extrapolation(runs, capsys) -> None:
    assert tables([str(runs["table3_resources"])]) == 0
    out = capsys.readouterr().out
    body = table_rows(out)
    assert [row[0].split(" (")[0] for row in body] == ["Two-stage", "One-stage", "Change"]
    for row in body[:2]:
        assert all(NUMBER.match(measured(cell)) for cell in row[1:]), row
    assert all(NUMBER.match(measured(cell)) for cell in body[2][1:6]), body[2]  # mIoU change may be 0 / 0
    assert measured(body[2][1]) == "-100.0%"  # one-stage stores nothing
    assert "C = 102 train scenes x 50 crops = 5100" in out
    for fmt, marker in (("csv", "Storage (TB) (paper)"), ("latex", r"\begin{tabular}")):
        assert tables([str(runs["table3_resources"]), "--format", fmt]) == 0
        assert marker in capsys.readouterr().out
