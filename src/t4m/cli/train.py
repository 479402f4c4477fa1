"""``t4m-train``: the Hydra entry point that trains a mapper (defaults: MiT-B0 + BAM, tiny world, CPU)."""

from __future__ import annotations

import json
import logging
import signal
from pathlib import Path
from typing import Any

import hydra
import lightning as L
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import DictConfig, OmegaConf
from rich.console import Console

from t4m.cli.config import build_trainer, config_dir, instantiate_group
from t4m.constants import CLASS_NAMES
from t4m.files import atomic_write_text
from t4m.metrics import flatten_metrics, format_metrics_rich
from t4m.training.baselines import majority_label_results
from t4m.training.callbacks import SkippedCrops, StopOnNonFiniteLoss, StoreConfig
from t4m.training.checkpoints import CHECKPOINT_DIR, find_checkpoint
from t4m.training.preemption import Preemption, ResumeState

METRICS_FILE = "metrics.json"

log = logging.getLogger(__name__)


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and optionally test) the model of ``cfg``; returns the final validation results.

    Writes ``metrics.json`` (flat final val metrics as fractions, the most-frequent-label reference
    ``baseline/miou`` and the parameter count ``params_m`` in millions)
    into the run folder for ``t4m-tables``.
    """
    L.seed_everything(cfg.seed, workers=True)
    output_dir = Path(cfg.paths.output_dir)
    ckpt_path = resume_checkpoint(cfg.get("ckpt_path"), output_dir)
    datamodule: L.LightningDataModule = hydra.utils.instantiate(cfg.data)
    task: L.LightningModule = hydra.utils.instantiate(cfg.model)
    preemption = Preemption(output_dir / CHECKPOINT_DIR)
    callbacks = [
        *instantiate_group(cfg.get("callbacks")),
        StoreConfig(OmegaConf.to_container(cfg, resolve=True)),
        ResumeState(),
        StopOnNonFiniteLoss(),
        SkippedCrops(),
        preemption,  # last: the others finish their epoch-end work before it stops the run
    ]
    trainer = build_trainer(cfg, callbacks, instantiate_group(cfg.get("logger")))
    try:
        trainer.fit(task, datamodule=datamodule, ckpt_path=ckpt_path)
    except SIGTERMException:
        signum = preemption.received or signal.SIGTERM
        if trainer.is_global_zero:
            resume = (
                f"checkpoint {preemption.saved}; resume with ckpt_path={preemption.saved} (or ckpt_path=last "
                f"and hydra.run.dir={output_dir})"
                if preemption.saved is not None
                else "before training started: no checkpoint written"
            )
            Console(stderr=True).print(
                f"stopped by {signal.Signals(signum).name} at epoch {trainer.current_epoch}, global step "
                f"{trainer.global_step}: {resume}"
            )
        raise SystemExit(128 + int(signum)) from None
    results = task.last_results.get("val", {})
    if cfg.get("test"):
        trainer.test(task, datamodule=datamodule, ckpt_path="best" if trainer.checkpoint_callback else None)
    if trainer.is_global_zero and results:
        report(cfg, task, datamodule, results, Path(cfg.paths.output_dir))
    return results


def resume_checkpoint(ckpt_path: str | None, output_dir: Path) -> Path | None:
    """The checkpoint to resume from (:func:`t4m.training.checkpoints.find_checkpoint`).

    ``ckpt_path=last`` in a sweep's job only looks in the job's own folder. With no ``ckpt_path``, a SLURM
    job that finds ``checkpoints/last.ckpt`` in its run folder was requeued after a preemption and
    resumes from it.
    """
    multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
    if ckpt_path is None and SLURMEnvironment.detect():
        found = find_checkpoint("last", output_dir, search_siblings=False)
        if found is not None:
            log.warning("SLURM job restarted: resuming from %s", found)
        return found
    return find_checkpoint(ckpt_path, output_dir, search_siblings=not multirun)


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
    flat = flatten_metrics(results)
    flat["baseline/miou"] = float(baseline["miou"])
    flat["params_m"] = sum(p.numel() for p in task.parameters()) / 1e6
    atomic_write_text(output_dir / METRICS_FILE, json.dumps(flat, indent=2))
    console.print(f"metrics: {output_dir / METRICS_FILE}")


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="train")
def _main(cfg: DictConfig) -> float | None:
    results = train(cfg)
    return float(results["miou"]) if results else None


def main() -> None:
    _main()


if __name__ == "__main__":
    main()
