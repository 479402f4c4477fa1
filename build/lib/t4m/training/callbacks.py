"""Callbacks: map snapshots after validation and the run's config stored in checkpoints."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_only

from t4m.viz import save_map_panel

CONFIG_KEY = "t4m_config"


class MapSnapshot(L.Callback):
    """After each validation, write a PNG (prediction | ground truth | observed) of one fixed val crop.

    Args:
        dirpath: folder for the PNGs; defaults to ``<trainer.log_dir>/maps``.
        sample_index: which val crop to draw (the same one every epoch).
    """

    def __init__(self, dirpath: str | None = None, sample_index: int = 0) -> None:
        self.dirpath = dirpath
        self.sample_index = sample_index
        self.last_path: Path | None = None

    def _folder(self, trainer: L.Trainer) -> Path:
        base = self.dirpath or str(Path(trainer.log_dir or trainer.default_root_dir) / "maps")
        return Path(base)

    @rank_zero_only
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        dataset = trainer.datamodule.dataset("val")
        sample = dataset[self.sample_index % len(dataset)]
        batch = {
            k: v.unsqueeze(0).to(pl_module.device) if isinstance(v, torch.Tensor) else v
            for k, v in sample.items()
        }
        with torch.no_grad():
            out = pl_module(batch)
        pred = out.logits.argmax(1)[0].cpu()
        folder = self._folder(trainer)
        folder.mkdir(parents=True, exist_ok=True)
        title = f"{sample['name']}  epoch {trainer.current_epoch}"
        for name in (f"epoch_{trainer.current_epoch:03d}.png", "latest.png"):
            save_map_panel(folder / name, pred, sample["semmap"], sample["observed"], title=title)
        self.last_path = folder / "latest.png"


class StoreConfig(L.Callback):
    """Keep the resolved run config inside every checkpoint, so ``t4m-eval`` can rebuild the model."""

    def __init__(self, config: dict[str, Any]) -> None:
        self.config = config

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        checkpoint[CONFIG_KEY] = self.config
