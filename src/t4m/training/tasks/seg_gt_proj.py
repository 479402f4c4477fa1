"""The task of ``model=seg_gt_proj``: the frames' ground-truth labels projected (Table 1's upper bound)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.layout import Batch
from t4m.models.baselines import SegGtProj
from t4m.models.trans4map import Trans4MapOutput
from t4m.training.tasks.base import FACTORIES, TopDownTask

__all__ = ["SegGtProjTask"]


class SegGtProjTask(TopDownTask):
    """Seg. GT -> Proj. (Table 1's upper bound): the frames' ground-truth labels (``semantic``) projected by
    the max-height rule; nothing is learned, so ``t4m-train`` only validates and tests it.

    Args:
        projector: map size, resolution, ceiling margin.
        fusion: ``"winner"`` or ``"vote"`` (:mod:`t4m.models.baselines.fusion`).
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        encoder, optimizer, scheduler: must be None. The config keeps the part slots of the learned
            pipelines (``model/encoder``, ``model/optim``) so that a table-wide override composes for every
            row; ``conf/model/seg_gt_proj.yaml`` empties them.
        scheduler_interval, class_balance: unused (kept with the optimiser slots).
    """

    needs_pixel_labels = True
    """The data module reads the frames' per-pixel labels for this pipeline (the others go without)."""

    def __init__(
        self,
        projector: MapProjector,
        fusion: str = "winner",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        encoder: Any = None,
        optimizer: Any = None,
        scheduler: Any = None,
        scheduler_interval: str = "epoch",
        class_balance: float = 0.0,
    ) -> None:
        for name, value in (("encoder", encoder), ("optimizer", optimizer), ("scheduler", scheduler)):
            if value is not None:
                raise ValueError(
                    f"seg_gt_proj learns nothing and takes no {name}; keep model.{name} null "
                    "(conf/model/seg_gt_proj.yaml)."
                )
        net = SegGtProj(projector, num_classes, fusion)
        super().__init__(net, None, None, scheduler_interval, num_classes, exclude_labels)
        self.save_hyperparameters(logger=False, ignore=["projector", "encoder", *FACTORIES])

    def _loss(self, batch: Batch) -> tuple[torch.Tensor | None, Trans4MapOutput]:
        return None, self(batch)
