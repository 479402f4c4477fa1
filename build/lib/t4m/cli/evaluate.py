"""``t4m-eval ckpt_path=PATH [split=val]``: evaluate a checkpoint and print the metric table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from t4m.cli.config import build_trainer, config_dir
from t4m.compat.formats import read_t4m_checkpoint
from t4m.constants import CLASS_NAMES
from t4m.metrics import flatten_metrics, format_metrics_markdown, format_metrics_rich
from t4m.training.callbacks import CONFIG_KEY


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a t4m checkpoint (written by ``t4m-train`` or ``t4m-convert``) from a local file.

    See :func:`t4m.compat.read_t4m_checkpoint` (FileNotFoundError / ValueError naming the path).
    """
    return read_t4m_checkpoint(path)


def evaluate(cfg: DictConfig) -> dict[str, torch.Tensor]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.split`` of ``cfg.data``; returns the metric results."""
    checkpoint = load_checkpoint(cfg.ckpt_path)
    run_cfg = OmegaConf.create(checkpoint[CONFIG_KEY])
    model_cfg = run_cfg.model
    if cfg.get("exclude_labels") is not None:
        model_cfg.exclude_labels = list(cfg.exclude_labels)
    data_cfg = run_cfg.data if cfg.get("data_from_checkpoint") else cfg.data
    L.seed_everything(cfg.seed, workers=True)
    task = hydra.utils.instantiate(model_cfg)
    task.load_state_dict(checkpoint["state_dict"])
    datamodule = hydra.utils.instantiate(data_cfg)
    datamodule.prepare_data()
    trainer = build_trainer(cfg, callbacks=[], loggers=[])
    trainer.validate(task, dataloaders=datamodule.loader(cfg.split), verbose=False)
    results = task.last_results["val"]
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "metrics.json").write_text(json.dumps(flatten_metrics(results), indent=2))
    (output_dir / "metrics.md").write_text(format_metrics_markdown(results, CLASS_NAMES))
    Console().print(format_metrics_rich(results, CLASS_NAMES))
    return results


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="eval")
def _main(cfg: DictConfig) -> None:
    evaluate(cfg)


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
