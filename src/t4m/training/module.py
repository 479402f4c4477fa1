"""The LightningModule that trains a Trans4Map-style mapper end to end."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.metrics import MapMetrics, flatten_metrics
from t4m.models.decoder import MapDecoder
from t4m.models.trans4map import Trans4Map, Trans4MapOutput
from t4m.training.checkpoints import plain_values

Batch = dict[str, Any]


def observed_cross_entropy(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Cross-entropy averaged over the cells where ``mask`` holds.

    Args:
        logits: (B, C, Hm, Wm) class scores.
        target: (B, Hm, Wm) labels.
        mask: (B, Hm, Wm) bool, the observed cells.

    Returns:
        Scalar loss; zero (with a gradient path) when no cell is observed.
    """
    loss = F.cross_entropy(logits, target, reduction="none")
    weight = mask.to(loss.dtype)
    return (loss * weight).sum() / weight.sum().clamp_min(1.0)


class MapSegmentationTask(L.LightningModule):
    """Egocentric frames in, allocentric semantic map out: loss, optimisation and map metrics.

    The parts are built by Hydra from ``model/backbone``, ``model/memory`` and friends and composed
    here into a :class:`~t4m.models.trans4map.Trans4Map`.

    Args:
        backbone: egocentric encoder, (N, 3, H, W) -> (N, 64, H/4, W/4).
        memory: allocentric memory (see :mod:`t4m.models.memory`).
        projector: depth + pose -> map cells (see :class:`~t4m.geometry.MapProjector`).
        optimizer: partial optimiser taking the parameters.
        scheduler: partial LR scheduler taking the optimiser, or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps. A per-step scheduler is
            also given ``total_steps``, the run's number of optimiser steps.
        modality: ``"rgb"`` or ``"rgbd"`` (``model.modality``); must be the backbone's modality.
        decoder: map decoder; defaults to the published one with ``num_classes`` outputs.
        num_classes: labels predicted.
        exclude_labels: labels left out of the metric means (Replica: fireplace).
    """

    def __init__(
        self,
        backbone: nn.Module,
        memory: nn.Module,
        projector: MapProjector,
        optimizer: Callable[..., torch.optim.Optimizer],
        scheduler: Callable[..., torch.optim.lr_scheduler.LRScheduler] | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgb",
        decoder: nn.Module | None = None,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
    ) -> None:
        super().__init__()
        # Plain values only, so that checkpoints load with torch.load(weights_only=True); the parts and
        # the optimiser / scheduler factories are recorded by the run config stored beside them.
        hparams = {"scheduler_interval": scheduler_interval, "modality": modality, "num_classes": num_classes}
        self.save_hyperparameters(plain_values({**hparams, "exclude_labels": exclude_labels}), logger=False)
        built = getattr(backbone, "modality", "rgb")
        if built != modality:
            raise ValueError(
                f"model.modality is {modality!r} but the backbone was built as {built!r}: set "
                f"model.modality={built} (or drop a separate model.backbone.modality override)."
            )
        decoder = decoder if decoder is not None else MapDecoder(memory.out_channels, num_classes)
        self.net = Trans4Map(encoder=backbone, memory=memory, decoder=decoder, projector=projector)
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}.")
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.val_metrics = MapMetrics(num_classes, exclude_labels=exclude_labels)
        self.test_metrics = MapMetrics(num_classes, exclude_labels=exclude_labels)
        self.last_results: dict[str, dict[str, torch.Tensor]] = {}

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(
            batch["rgb"],
            batch["depth"],
            batch["pose"],
            batch["intrinsics"],
            batch["world_shift"],
            indices=batch.get("indices"),
        )

    def _loss(self, batch: Batch) -> tuple[torch.Tensor, Trans4MapOutput]:
        out = self(batch)
        mask = batch["observed"] & out.observed
        return observed_cross_entropy(out.logits, batch["semmap"], mask), out

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        loss, _ = self._loss(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=batch["rgb"].shape[0], sync_dist=True)
        return loss

    def _eval_step(self, batch: Batch, stage: str, metrics: MapMetrics) -> None:
        loss, out = self._loss(batch)
        metrics.update(out.logits.argmax(1), batch["semmap"], batch["observed"])
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=batch["rgb"].shape[0], sync_dist=True)

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        self._eval_step(batch, "val", self.val_metrics)

    def test_step(self, batch: Batch, batch_idx: int) -> None:
        self._eval_step(batch, "test", self.test_metrics)

    def _log_epoch(self, stage: str, metrics: MapMetrics) -> None:
        # compute() reduces the confusion matrix over all processes, so every rank holds the same values;
        # sync_dist then averages identical numbers (and keeps Lightning from warning about DDP logging).
        results = metrics.compute()
        metrics.reset()
        self.last_results[stage] = {k: v.detach().cpu() for k, v in results.items()}
        scalars = {f"{stage}/{k}": v for k, v in flatten_metrics(results).items()}
        self.log(f"{stage}/miou", scalars.pop(f"{stage}/miou"), prog_bar=True, sync_dist=True)
        self.log_dict(scalars, sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val", self.val_metrics)

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test", self.test_metrics)

    def configure_optimizers(self) -> dict[str, Any]:
        optimizer = self.optimizer_factory(params=self.parameters())
        if self.scheduler_factory is None:
            return {"optimizer": optimizer}
        kwargs = {}
        if self.scheduler_interval == "step":
            kwargs["total_steps"] = int(self.trainer.estimated_stepping_batches)
        scheduler = self.scheduler_factory(optimizer=optimizer, **kwargs)
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": self.scheduler_interval},
        }
