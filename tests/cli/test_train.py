"""The Hydra entry points, run through Hydra's compose API on a tiny world."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from omegaconf import open_dict

from t4m.cli.evaluate import evaluate
from t4m.cli.train import train
from t4m.constants import CLASS_NAMES
from tests.conftest import compose_config, tiny_overrides


def test_fast_dev_run_writes_metrics_and_map(tiny_world: Path, tmp_path: Path) -> None:
    cfg = compose_config("train", tiny_overrides(tiny_world, tmp_path))
    results = train(cfg)
    assert set(results) >= {"acc", "miou", "mrecall", "mprecision", "iou"}
    assert 0.0 <= float(results["acc"]) <= 1.0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["miou"] == pytest.approx(float(results["miou"]), nan_ok=True)
    assert "baseline/miou" in metrics
    assert (tmp_path / "maps" / "latest.png").stat().st_size > 1000


def test_gru_memory_by_override(tiny_world: Path, tmp_path: Path) -> None:
    cfg = compose_config("train", [*tiny_overrides(tiny_world, tmp_path), "model/memory=gru"])
    assert cfg.model.memory.name == "gru"
    train(cfg)


def test_train_then_eval_from_checkpoint(tiny_world: Path, tmp_path: Path) -> None:
    overrides = [o for o in tiny_overrides(tiny_world, tmp_path) if "fast_dev_run" not in o]
    overrides += ["trainer.max_epochs=1", "+trainer.limit_train_batches=1", "+trainer.limit_val_batches=1"]
    train(compose_config("train", overrides))
    ckpt = tmp_path / "checkpoints" / "last.ckpt"
    assert ckpt.exists()
    eval_dir = tmp_path / "eval"
    cfg = compose_config(
        "eval",
        [f"ckpt_path={ckpt}", "split=val", f"data.root={tiny_world}", f"paths.output_dir={eval_dir}"],
    )
    results = evaluate(cfg)
    assert (eval_dir / "metrics.md").read_text().count("|") > 10
    stored = json.loads((eval_dir / "metrics.json").read_text())
    assert stored["acc"] == pytest.approx(float(results["acc"]))
    with (eval_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["label", "class", "excluded", "iou", "recall", "precision"]  # no BF1 on crops
    assert [row["class"] for row in rows] == [*CLASS_NAMES, "mean"]
    assert float(rows[-1]["iou"]) == pytest.approx(stored["miou"], abs=1e-6)
    assert all(row["iou"] == "" or 0.0 <= float(row["iou"]) <= 1.0 for row in rows)


def test_eval_missing_checkpoint_names_path(tmp_path: Path) -> None:
    cfg = compose_config("eval", [f"ckpt_path={tmp_path / 'nope.ckpt'}", f"paths.output_dir={tmp_path}"])
    with pytest.raises(FileNotFoundError, match=r"nope\.ckpt"):
        evaluate(cfg)


def test_eval_rejects_foreign_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "foreign.pth"
    torch.save({"model_state": {}}, path)
    cfg = compose_config("eval", [f"ckpt_path={path}", f"paths.output_dir={tmp_path}"])
    with (
        open_dict(cfg),
        pytest.raises(ValueError, match=r"published Trans4Map/SMNet checkpoint.*t4m-convert"),
    ):
        evaluate(cfg)


def test_multirun_then_tables(tiny_world: Path, tmp_path: Path) -> None:
    """``t4m-train -m model/memory=gru,bam`` then ``t4m-tables`` on the sweep folder."""
    import subprocess
    import sys

    from t4m.cli.tables import main as tables

    sweep = tmp_path / "sweep"
    overrides = [o for o in tiny_overrides(tiny_world, tmp_path) if not o.startswith("paths.output_dir")]
    cmd = [sys.executable, "-m", "t4m.cli.train", "-m", "model/memory=gru,bam", f"hydra.sweep.dir={sweep}"]
    proc = subprocess.run([*cmd, *overrides, "logger=csv"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in sweep.iterdir() if p.is_dir()) == ["0", "1"]
    assert all((sweep / job / "metrics.json").is_file() for job in ("0", "1"))
    assert tables([str(sweep), "--metrics", "miou"]) == 0


DOCUMENTED_OPTIONS = ["logger=csv", "logger=none", "callbacks=none", "trainer=gpu"]
"""The README's options of logger/, callbacks/ and trainer/ besides the defaults (test above) and
trainer=ddp (tests/training/test_ddp.py runs it on two CPU processes)."""


@pytest.mark.parametrize("option", DOCUMENTED_OPTIONS)
def test_documented_option_fast_dev_runs_with_the_other_defaults(
    option: str, tiny_world: Path, tmp_path: Path
) -> None:
    overrides = tiny_overrides(tiny_world, tmp_path)
    if option.startswith("callbacks="):
        overrides = [o for o in overrides if not o.startswith("callbacks.")]
    device = []
    if option == "trainer=gpu" and not torch.cuda.is_available():
        # without CUDA the rest of gpu.yaml still runs: bf16-mixed (or its fp32 fallback), benchmark, devices
        device = ["trainer.accelerator=cpu"]
    results = train(compose_config("train", [*overrides, option, *device]))
    assert 0.0 <= float(results["acc"]) <= 1.0
    assert (tmp_path / "metrics.json").is_file()


def test_submitit_local_sweep_then_tables(tiny_world: Path, tmp_path: Path, capsys) -> None:
    """``t4m-train -m hydra/launcher=local ...``: submitit runs each job as a process of its own."""

    from t4m.cli.tables import main as tables
    from tests.conftest import run_python

    pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install hydra-submitit-launcher")
    sweep = tmp_path / "sweep"
    overrides = [o for o in tiny_overrides(tiny_world, tmp_path) if not o.startswith("paths.output_dir")]
    cmd = ["-m", "t4m.cli.train", "-m", "hydra/launcher=local", "model/memory=gru,bam"]
    run_python([*cmd, f"hydra.sweep.dir={sweep}", *overrides, "logger=csv", "data.frames=2"], timeout=900)
    assert (sweep / ".submitit").is_dir()  # the jobs went through submitit
    assert all((sweep / job / "metrics.json").is_file() for job in ("0", "1"))
    assert tables([str(sweep), "--metrics", "miou"]) == 0
    table = capsys.readouterr().out
    assert "model/memory" in table and "gru" in table and "bam" in table and "unfinished" not in table
