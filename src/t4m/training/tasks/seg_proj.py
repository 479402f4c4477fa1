"""The task of ``model=seg_proj``: an egocentric segmenter trained on the frames' labels, its labels
projected (the paper's Fig. 2 (b))."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.layout import Batch
from t4m.models.baselines import SegGtProj, Segmenter, SegProj
from t4m.models.trans4map import Trans4MapOutput
from t4m.training.tasks.base import (
    FACTORIES,
    Optimizer,
    Scheduler,
    TopDownTask,
    check_modality,
    projection_args,
)

__all__ = ["SegProjTask"]


class SegProjTask(TopDownTask):
    """Seg. -> Proj.: an egocentric segmenter (any backbone + per-pixel head) trained with cross-entropy on
    the frames' labels (``semantic``, every pixel); the map is its labels projected (``fusion``).

    Validation and test score the projected map like every pipeline; the logged loss is the per-pixel one.

    Args:
        encoder: egocentric encoder.
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.tasks.base.MapTask`.
        modality: ``"rgb"`` or ``"rgbd"``; must be the encoder's.
        fusion: ``"winner"`` (Seg. -> Proj.) or ``"vote"`` (label-histogram fusion).
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the class-weight exponent of the loss (see :class:`~t4m.training.tasks.base.MapTask`).
    """

    needs_pixel_labels = True
    """The data module reads the frames' per-pixel labels for this pipeline (the others go without)."""

    def __init__(
        self,
        encoder: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgb",
        fusion: str = "winner",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        check_modality(encoder, modality)
        net = SegProj(Segmenter(encoder, num_classes), SegGtProj(projector, num_classes, fusion))
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(logger=False, ignore=["encoder", "projector", *FACTORIES])

    def pixel_loss(self, batch: Batch, logits: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of (B, T, C, H, W) logits against the frames' (B, T, H, W) labels."""
        if "semantic" not in batch:
            raise ValueError(
                "seg_proj trains on the frames' ground-truth labels, but the batch has no 'semantic': the "
                "crop files need a 'semantic' (T, H, W) dataset (the procedural world and t4m-data write it)."
            )
        return F.cross_entropy(
            logits.flatten(0, 1), batch["semantic"].flatten(0, 1).long(), weight=self.loss_weights()
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        return self.pixel_loss(batch, self.net.segment(batch))

    def _loss(self, batch: Batch) -> tuple[torch.Tensor, Trans4MapOutput]:
        logits = self.net.segment(batch)
        return self.pixel_loss(batch, logits), self.net.project(batch, logits, *projection_args(batch))
