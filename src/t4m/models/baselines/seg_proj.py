"""Seg. -> Proj. (the paper's Fig. 2 (b)): an egocentric segmenter, then its labels projected onto the map."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from t4m.geometry import MapProjector
from t4m.models.baselines.mapper import Frames, require
from t4m.models.baselines.seg_gt_proj import SegGtProj
from t4m.models.baselines.segmenter import Segmenter
from t4m.models.trans4map import Trans4MapOutput

__all__ = ["SegProj"]


class SegProj(nn.Module):
    """Seg. -> Proj.: segment every frame with an egocentric :class:`Segmenter`, project its labels.

    Args:
        segmenter: frames -> per-pixel logits.
        projection: the label projection of the segmenter's argmax labels (its fusion: winner or vote).
    """

    def __init__(self, segmenter: Segmenter, projection: SegGtProj) -> None:
        super().__init__()
        self.segmenter = segmenter
        self.projection = projection

    @property
    def projector(self) -> MapProjector:
        return self.projection.projector

    def segment(self, frames: Frames) -> Tensor:
        """(B, T, num_classes, H, W) per-pixel logits of the frames."""
        depth = frames.get("depth") if self.segmenter.uses_depth else None
        return self.segmenter(require(frames, "rgb", "RGB frames (B, T, 3, H, W)"), depth)

    def project(
        self, frames: Frames, logits: Tensor, intrinsics: Tensor, world_shift: Tensor
    ) -> Trans4MapOutput:
        """The map of the frames' labels ``logits.argmax(2)`` (logits (B, T, C, H, W) of :meth:`segment`)."""
        return self.projection({**frames, "semantic": logits.argmax(2)}, intrinsics, world_shift)

    def forward(self, frames: Frames, intrinsics: Tensor, world_shift: Tensor) -> Trans4MapOutput:
        return self.project(frames, self.segment(frames), intrinsics, world_shift)

    @torch.no_grad()
    def infer_tour(
        self,
        chunks: Sequence[Frames],
        map_size: Sequence[int],
        intrinsics: Tensor | None = None,
        world_shift: Tensor | None = None,
    ) -> Trans4MapOutput:
        """A whole tour: each chunk segmented, its labels fused top-down (see :class:`TopDownMapper`)."""
        return self.projection.infer_tour(_Segmented(self, chunks), map_size, intrinsics, world_shift)


class _Segmented(Sequence[dict[str, Tensor]]):
    """Lazy view of tour chunks whose ``semantic`` is the segmenter's prediction."""

    def __init__(self, pipeline: SegProj, chunks: Sequence[Frames]) -> None:
        self.pipeline = pipeline
        self.chunks = chunks

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, k: int) -> dict[str, Tensor]:  # type: ignore[override]
        chunk = self.chunks[k]
        return {**chunk, "semantic": self.pipeline.segment(chunk).argmax(2)}
