"""The base of every mapping task: :class:`MapTask`, a LightningModule with the map loss, the map metrics,
the optimiser and its schedule around a pipeline's ``net``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_info
from torch import nn
from torchmetrics import MeanMetric

from t4m.constants import CLASS_NAMES, NUM_CLASSES
from t4m.data.loading import EmptyBatch
from t4m.layout import Batch
from t4m.metrics import MapMetrics, flatten_metrics
from t4m.models.decoder import MapDecoder
from t4m.models.trans4map import Trans4MapOutput
from t4m.training.checkpoints import plain_values
from t4m.training.label_stats import label_histogram
from t4m.training.tasks.losses import balanced_class_weights, observed_cross_entropy, zero_loss

__all__ = [
    "FACTORIES",
    "MapTask",
    "Optimizer",
    "Scheduler",
    "TopDownTask",
    "build_decoder",
    "check_modality",
    "projection_args",
]

Optimizer = Callable[..., torch.optim.Optimizer]
Scheduler = Callable[..., torch.optim.lr_scheduler.LRScheduler]
FACTORIES = ["optimizer", "scheduler"]
"""Constructor arguments that are partial objects: left out of the saved hyper-parameters (the run config
stored beside them in every checkpoint names them)."""


class MapTask(L.LightningModule):
    """A mapping pipeline under training: loss, optimisation and map metrics around a ``net``.

    Subclasses build ``net`` (the pipeline's module) and may change :meth:`forward` (batch -> map output)
    and :meth:`_loss`; the rest (logging, validation / test metrics, optimiser and schedule) is shared by
    every pipeline's task in :mod:`t4m.training.tasks`.

    Args:
        net: the pipeline's module; :meth:`forward` maps a batch through it.
        optimizer: partial optimiser taking the trainable parameters, or ``None`` for a pipeline that learns
            nothing.
        scheduler: partial LR scheduler taking the optimiser, or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps. A per-step scheduler is
            also given ``total_steps``, the run's number of optimiser steps.
        num_classes: labels predicted.
        exclude_labels: labels left out of the metric means (Replica: fireplace).
        class_balance: exponent ``p`` of the map loss's class weights ``w_c ~ f_c ** -p``, ``f_c`` the
            share of label ``c`` on the training split's observed cells (counted when fitting starts):
            0 is the published plain cross-entropy, 0.5 weighs by the inverse square root of the frequency,
            1 by its inverse.
    """

    def __init__(
        self,
        net: nn.Module,
        optimizer: Callable[..., torch.optim.Optimizer] | None,
        scheduler: Callable[..., torch.optim.lr_scheduler.LRScheduler] | None = None,
        scheduler_interval: str = "epoch",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        super().__init__()
        self.net = net
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch' or 'step', got {scheduler_interval!r}.")
        if not class_balance >= 0:
            raise ValueError(
                f"model.class_balance must be >= 0 (0: plain cross-entropy, 0.5: inverse square-root "
                f"frequency weights), got {class_balance!r}."
            )
        self.class_balance = float(class_balance)
        # recounted from the training data at every fit (also when resuming), so not saved with the weights
        self.register_buffer("class_weights", torch.ones(num_classes), persistent=False)
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.val_metrics = MapMetrics(num_classes, exclude_labels=exclude_labels)
        self.test_metrics = MapMetrics(num_classes, exclude_labels=exclude_labels)
        # the loss's mean over every process's crops, weighted by crop count: a process whose crops were all
        # unreadable (data.skip_bad) adds nothing to it but still takes part in its reduction
        self.val_loss = MeanMetric(nan_strategy="disable")
        self.test_loss = MeanMetric(nan_strategy="disable")
        self.last_results: dict[str, dict[str, torch.Tensor]] = {}

    @property
    def learns(self) -> bool:
        """Whether training changes anything: the pipeline has an optimiser and trainable parameters."""
        return self.optimizer_factory is not None and any(p.requires_grad for p in self.parameters())

    def resource_report(self) -> dict[str, float]:
        """What the pipeline needs beyond training itself, for Table 3: ``storage_bytes`` on disk beside
        the dataset (the two-stage pipeline's stored features; 0 for one-stage pipelines)."""
        return {"storage_bytes": 0.0}

    def setup(self, stage: str) -> None:
        if stage == "fit" and self.class_balance > 0:
            self.count_class_weights(self.trainer.datamodule)

    def count_class_weights(self, datamodule: Any) -> None:
        """Set the map loss's class weights from the label counts of ``datamodule``'s training split."""
        if not hasattr(datamodule, "dataset"):
            raise ValueError(
                f"model.class_balance={self.class_balance} counts the labels of the training split, which "
                f"needs a t4m data module (data=...), not {type(datamodule).__name__}; or set "
                "model.class_balance=0."
            )
        counts = label_histogram(datamodule, "train", num_classes=len(self.class_weights))
        self.class_weights.copy_(balanced_class_weights(counts, self.class_balance))
        names = CLASS_NAMES if len(CLASS_NAMES) == len(counts) else range(len(counts))
        weights = ", ".join(f"{n} {w:.2f}" for n, w in zip(names, self.class_weights.tolist(), strict=True))
        rank_zero_info(f"model.class_balance={self.class_balance}: the map loss weighs {weights}")

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(
            batch["rgb"],
            batch["depth"],
            batch["pose"],
            batch["intrinsics"],
            batch["world_shift"],
            indices=batch.get("indices"),
        )

    def _loss(self, batch: Batch) -> tuple[torch.Tensor | None, Trans4MapOutput]:
        """(loss or None for a pipeline without one, map output) of a batch: cross-entropy on the cells
        both the ground truth and the frames observe."""
        out = self(batch)
        mask = batch["observed"] & out.observed
        return observed_cross_entropy(out.logits, batch["semmap"], mask, self.loss_weights()), out

    def loss_weights(self) -> torch.Tensor | None:
        """(C,) the map loss's class weights, or ``None`` for the plain cross-entropy."""
        return self.class_weights if self.class_balance > 0 else None

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """The loss a training step minimises (default: the map loss of :meth:`_loss`)."""
        loss, _ = self._loss(batch)
        if loss is None:
            raise ValueError(f"{type(self).__name__} has no training loss: it learns nothing.")
        return loss

    def training_step(self, batch: Batch | EmptyBatch, batch_idx: int) -> torch.Tensor:
        if isinstance(batch, EmptyBatch):  # every crop unreadable, under DDP: a step of zero gradients
            loss, crops = zero_loss(self), 0
        else:
            loss, crops = self.training_loss(batch), batch["depth"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=crops, sync_dist=True)
        return loss

    def _eval_step(
        self, batch: Batch | EmptyBatch, metrics: MapMetrics, loss_mean: MeanMetric
    ) -> Trans4MapOutput | None:
        """Update ``metrics`` and ``loss_mean`` with a batch; -> its map output (None for an empty batch)."""
        if isinstance(batch, EmptyBatch):  # every crop unreadable, under DDP: a step that adds nothing
            return None
        loss, out = self._loss(batch)
        metrics.update(out.logits.argmax(1), batch["semmap"], batch["observed"])
        if loss is not None:
            loss_mean.update(loss.detach(), weight=batch["depth"].shape[0])
        return out

    def validation_step(self, batch: Batch | EmptyBatch, batch_idx: int) -> None:
        self._eval_step(batch, self.val_metrics, self.val_loss)

    def test_step(self, batch: Batch | EmptyBatch, batch_idx: int) -> None:
        self._eval_step(batch, self.test_metrics, self.test_loss)

    def _log_epoch(self, stage: str, metrics: MapMetrics, loss_mean: MeanMetric) -> None:
        # Every process logs the same keys, also one that evaluated no crop (all unreadable): the loss of
        # a pipeline that learns (seg_gt_proj has none), its mean over all processes' crops.
        if self.learns:
            self.log(f"{stage}/loss", loss_mean.compute(), prog_bar=True, sync_dist=True)
        loss_mean.reset()
        # compute() reduces the confusion matrix over all processes, so every rank holds the same values;
        # sync_dist then averages identical numbers (and keeps Lightning from warning about DDP logging).
        results = metrics.compute()
        metrics.reset()
        self.last_results[stage] = {k: v.detach().cpu() for k, v in results.items()}
        scalars = {f"{stage}/{k}": v for k, v in flatten_metrics(results).items()}
        self.log(f"{stage}/miou", scalars.pop(f"{stage}/miou"), prog_bar=True, sync_dist=True)
        self.log_dict(scalars, sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        self._log_epoch("val", self.val_metrics, self.val_loss)

    def on_test_epoch_end(self) -> None:
        self._log_epoch("test", self.test_metrics, self.test_loss)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # plain values only (no omegaconf containers), so that checkpoints load with weights_only=True
        if "hyper_parameters" in checkpoint:
            checkpoint["hyper_parameters"] = plain_values(checkpoint["hyper_parameters"])

    def configure_optimizers(self) -> dict[str, Any]:
        if self.optimizer_factory is None:
            raise ValueError(f"{type(self).__name__} learns nothing: it has no optimizer to configure.")
        optimizer = self.optimizer_factory(params=[p for p in self.parameters() if p.requires_grad])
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


class TopDownTask(MapTask):
    """A :class:`MapTask` around a top-down pipeline (:mod:`t4m.models.baselines`), whose ``net`` maps a
    batch's frames given :func:`projection_args`."""

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(batch, *projection_args(batch))


def check_modality(encoder: nn.Module, modality: str) -> None:
    """Raise when ``model.modality`` is not the modality the encoder was built with."""
    built = getattr(encoder, "modality", "rgb")
    if built != modality:
        raise ValueError(
            f"model.modality is {modality!r} but the encoder was built as {built!r}: set "
            f"model.modality={built} (or drop a separate model.encoder.modality override)."
        )


def projection_args(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """(intrinsics (3, 3) or (B, 3, 3) pixels, world_shift (B, 3) metres) of a batch: what the top-down
    pipelines (:mod:`t4m.models.baselines`) take beside the frames."""
    return batch["intrinsics"], batch["world_shift"]


def build_decoder(factory: Callable[..., nn.Module] | None, memory: nn.Module, num_classes: int) -> nn.Module:
    """The map decoder of a memory-based pipeline: ``factory(in_channels=memory.out_channels)`` (the
    ``model/decoder`` config, a partial), or the published :class:`~t4m.models.decoder.MapDecoder` if
    None."""
    if factory is None:
        return MapDecoder(memory.out_channels, num_classes)
    return factory(in_channels=memory.out_channels)
