"""Callbacks: map snapshots, the run's config in checkpoints, the non-finite-loss stop, skipped crops."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_only

from t4m.data.smnet import DatasetFormatError
from t4m.training.precision import trained_precision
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
        try:
            sample = dataset[self.sample_index % len(dataset)]
        except DatasetFormatError as err:
            if not getattr(trainer.datamodule, "skip_bad", False):
                raise
            warnings.warn(
                f"data.skip_bad: no map snapshot this epoch, its crop is unreadable: {err}", stacklevel=2
            )
            return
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
    """Keep the resolved run config inside every checkpoint, so ``t4m-eval`` can rebuild the model.

    Its ``trainer.precision`` is the precision the run trained in (:func:`trained_precision`): ``32-true``
    where a requested ``bf16-mixed`` fell back to float32 on a device without native bf16.
    """

    def __init__(self, config: dict[str, Any]) -> None:
        self.config = config

    def on_save_checkpoint(
        self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        config = self.config
        if isinstance(config.get("trainer"), dict):
            config = {**config, "trainer": {**config["trainer"], "precision": trained_precision(trainer)}}
        checkpoint[CONFIG_KEY] = config


class NonFiniteLossError(FloatingPointError):
    """Training produced a NaN or infinite loss (raised before the step that would spread it)."""


class StopOnNonFiniteLoss(L.Callback):
    """Stop training with :class:`NonFiniteLossError` when the loss is not finite, before its backward pass.

    The error names the global step and the batch's crop files; no optimiser step has used the loss, and
    no checkpoint is written after it (checkpoints are saved at batch and epoch ends), so the last
    checkpoint keeps the last good weights. Under DDP every process stops at the same step.
    """

    def __init__(self) -> None:
        self.crops: list[str] = []

    def on_train_batch_start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        names = batch.get("name", []) if isinstance(batch, dict) else []
        dataset = getattr(getattr(trainer, "datamodule", None), "datasets", {}).get("train")
        path = getattr(dataset, "crop_path", None)
        self.crops = [str(path(n)) if path is not None else str(n) for n in names]

    def on_before_backward(
        self, trainer: L.Trainer, pl_module: L.LightningModule, loss: torch.Tensor
    ) -> None:
        finite = bool(torch.isfinite(loss.detach()).all())
        everywhere = (
            trainer.strategy.reduce_boolean_decision(finite, all=True) if trainer.world_size > 1 else finite
        )
        if everywhere:
            return
        where = (
            f"loss {float(loss.detach().float().mean())}; the batch's crops: {', '.join(self.crops) or '?'}"
            if not finite
            else "on another process (its error names the crops)"
        )
        raise NonFiniteLossError(
            f"non-finite training loss at global step {trainer.global_step} (epoch "
            f"{trainer.current_epoch}, batch {trainer.fit_loop.epoch_loop.batch_idx}), {where}. Training "
            "stopped before this step; the last checkpoint holds the last good weights. Check these crops "
            "(t4m-data check), lower model.optimizer.lr, or train in full precision "
            "(trainer.precision=32-true)."
        )


def _loaders(loaders: Any) -> Iterable[Any]:
    if loaders is None:
        return []
    if isinstance(loaders, dict):
        return loaders.values()
    return loaders if isinstance(loaders, list | tuple) else [loaders]


class SkippedCrops(L.Callback):
    """Each epoch, log how many crops ``data.skip_bad`` skipped because they failed to read
    (``data/skipped_crops`` for training, ``data/skipped_crops_val`` for validation; summed over
    processes) and warn with their files. Loaders report them in a ``skipped`` list
    (:class:`t4m.data.loading.CropLoader`).
    """

    def _report(self, stage: str, loaders: Any, pl_module: L.LightningModule, key: str) -> None:
        skipped = []
        for loader in _loaders(loaders):
            found = getattr(loader, "skipped", None)
            if found:
                skipped.extend(found)
                found.clear()
        if not any(hasattr(loader, "skipped") for loader in _loaders(loaders)):
            return
        pl_module.log(key, float(len(skipped)), reduce_fx="sum", sync_dist=True)
        if skipped:
            details = "; ".join(crop.error for crop in skipped[:3])
            warnings.warn(
                f"data.skip_bad: skipped {len(skipped)} unreadable {stage} crop(s) this epoch: {details}",
                stacklevel=2,
            )

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._report("training", trainer.train_dataloader, pl_module, "data/skipped_crops")

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.sanity_checking:
            self._report("validation", trainer.val_dataloaders, pl_module, "data/skipped_crops_val")
