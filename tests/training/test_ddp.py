"""trainer=ddp runs Lightning's DDP (gloo on two CPU processes) and metrics reduce over both."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_python, tiny_overrides


def test_ddp_two_cpu_processes_reduce_metrics(tiny_world: Path, tmp_path: Path) -> None:
    probe = tmp_path / "probe"
    overrides = [
        *tiny_overrides(tiny_world, tmp_path / "run"),
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "data.batch_size=1",
        "logger=none",  # the LR monitor of the default callbacks is left out, with a warning
        "+callbacks.probe._target_=tests.training.ddp_probe.ReductionProbe",
        f"+callbacks.probe.dirpath={probe}",
    ]
    proc = run_python(["-m", "t4m.cli.train", *overrides], cwd=tmp_path)
    assert "Grad strides do not match bucket view strides" not in proc.stderr  # no copies into buckets
    records = [json.loads((probe / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert all(r["world_size"] == 2 for r in records)
    assert records[0]["pid"] != records[1]["pid"]
    total = records[0]["local_cells"] + records[1]["local_cells"]
    for r in records:
        # Every process reports the confusion matrix summed over both processes' batches...
        assert r["reduced_cells"] == total
        assert 0 < r["local_cells"] < total
        # ...and logs the metric computed from it.
        assert abs(r["logged_acc"] - r["reduced_acc"]) < 1e-6
