"""The task of ``model=proj_seg``: a 2D segmenter trained with the map loss on the frames' projected RGB and
height (the paper's Fig. 2 (a))."""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.models.baselines import ProjSeg, Segmenter
from t4m.training.tasks.base import (
    FACTORIES,
    Optimizer,
    Scheduler,
    TopDownTask,
    check_modality,
)

__all__ = ["ProjSegTask"]


class ProjSegTask(TopDownTask):
    """Proj. -> Seg.: each crop's frames projected into a top-down RGB (+ height) image by the max-height
    rule, then a 2D segmentation network (any backbone + per-pixel head) trained with the map loss.

    Args:
        encoder: the 2D network's encoder; RGB-D (``modality="rgbd"``) reads the height map as depth.
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.tasks.base.MapTask`.
        modality: ``"rgb"`` (image only) or ``"rgbd"`` (image + height); must be the encoder's.
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the class-weight exponent of the loss (see :class:`~t4m.training.tasks.base.MapTask`).
    """

    def __init__(
        self,
        encoder: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgbd",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        check_modality(encoder, modality)
        net = ProjSeg(Segmenter(encoder, num_classes), projector)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(logger=False, ignore=["encoder", "projector", *FACTORIES])
