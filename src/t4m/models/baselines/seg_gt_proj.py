"""Seg. GT -> Proj. (the paper's Table 1 upper bound): the frames' per-pixel labels projected onto the map."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.models.baselines.fusion import TopDownFusion, check_fusion, check_labels
from t4m.models.baselines.mapper import Frames, TopDownMapper, require

__all__ = ["SegGtProj"]


class SegGtProj(TopDownMapper):
    """Per-pixel labels (``frames["semantic"]``) projected onto the map: Seg. GT -> Proj. with the frames'
    ground truth, and the second stage of Seg. -> Proj.

    Args:
        projector: map size, resolution, ceiling margin.
        num_classes: label set size.
        fusion: ``"winner"`` (the highest point's label) or ``"vote"`` (the most frequent label of the
            cell's points), see :mod:`t4m.models.baselines.fusion`.

    The logits are one-hot (1 for the cell's label, 0 elsewhere; void where unobserved), so that the
    argmax, the metrics and the whole-floor evaluation treat them like a network's scores.
    """

    def __init__(
        self, projector: MapProjector, num_classes: int = NUM_CLASSES, fusion: str = "winner"
    ) -> None:
        self.fusion = check_fusion(fusion)
        super().__init__(projector, vote_classes=num_classes if fusion == "vote" else None)
        self.num_classes = num_classes

    def pixel_values(self, frames: Frames) -> tuple[Tensor, Tensor | None]:
        labels = require(
            frames, "semantic", "per-pixel labels (B, T, H, W); the crop or tour files need them"
        )
        check_labels(labels, self.num_classes)
        return labels[:, :, None], labels if self.fusion == "vote" else None

    def decode(self, fused: TopDownFusion) -> Tensor:
        return F.one_hot(fused.labels(self.fusion), self.num_classes).permute(0, 3, 1, 2).float()
