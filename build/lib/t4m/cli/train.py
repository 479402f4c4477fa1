"""``t4m-train``: the Hydra entry point that trains a mapper (defaults: MiT-B0 + BAM, tiny world, CPU)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from t4m.cli.config import build_trainer, config_dir, instantiate_group
from t4m.constants import CLASS_NAMES
from t4m.metrics import flatten_metrics, format_metrics_rich
from t4m.training.baselines import majority_label_results
from t4m.training.callbacks import StoreConfig

METRICS_FILE = "metrics.json"


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and optionally test) the model of ``cfg``; returns the final validation results.

    Writes ``metrics.json`` (flat final val metrics as fractions, the most-frequent-label reference
    ``baseline/miou`` and the parameter count ``params_m`` in millions)
    into the run folder for ``t4m-tables``.
    """
    L.seed_everything(cfg.seed, workers=True)
    datamodule: L.LightningDataModule = hydra.utils.instantiate(cfg.data)
    task: L.LightningModule = hydra.utils.instantiate(cfg.model)
    callbacks = [
        *instantiate_group(cfg.get("callbacks")),
        StoreConfig(OmegaConf.to_container(cfg, resolve=True)),
    ]
    trainer = build_trainer(cfg, callbacks, instantiate_group(cfg.get("logger")))
    trainer.fit(task, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    results = task.last_results.get("val", {})
    if cfg.get("test"):
        trainer.test(task, datamodule=datamodule, ckpt_path="best" if trainer.checkpoint_callback else None)
    if trainer.is_global_zero and results:
        report(cfg, task, datamodule, results, Path(cfg.paths.output_dir))
    return results


def report(
    cfg: DictConfig,
    task: L.LightningModule,
    datamodule: L.LightningDataModule,
    results: dict,
    output_dir: Path,
) -> None:
    """Print the metric table beside the most-frequent-label reference and save ``metrics.json``."""
    console = Console()
    console.print(format_metrics_rich(results, CLASS_NAMES))
    baseline = majority_label_results(datamodule, exclude_labels=cfg.model.get("exclude_labels", ()))
    console.print(
        f"mIoU {100 * float(results['miou']):.2f}% vs {100 * float(baseline['miou']):.2f}% "
        f"when predicting the most frequent training label everywhere"
    )
    output_dir.mkdir(parents=True, exist_ok=True)
    flat = flatten_metrics(results)
    flat["baseline/miou"] = float(baseline["miou"])
    flat["params_m"] = sum(p.numel() for p in task.parameters()) / 1e6
    (output_dir / METRICS_FILE).write_text(json.dumps(flat, indent=2))
    console.print(f"metrics: {output_dir / METRICS_FILE}")


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="train")
def _main(cfg: DictConfig) -> float | None:
    results = train(cfg)
    return float(results["miou"]) if results else None


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
