"""The base of the top-down baselines: frames fused per map cell (:class:`.fusion.TopDownFusion`), then
decoded into map logits, with the interface of :class:`~t4m.models.trans4map.Trans4Map`'s whole-floor side.

Each baseline maps a dict of frames ``{"rgb" (B, T, 3, H, W), "depth" (B, T, H, W) metres, "pose"
(B, T, 4, 4), "semantic" (B, T, H, W) labels}`` (a training batch or a tour chunk) onto the map and returns
a :class:`~t4m.models.trans4map.Trans4MapOutput` (logits (B, C, Hm, Wm), observed (B, Hm, Wm)), so the same
metrics, losses and whole-floor evaluation (:mod:`t4m.evaluation`, through :meth:`infer_tour`) serve them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor, nn

from t4m.geometry import MapProjector
from t4m.models.baselines.fusion import TopDownFusion
from t4m.models.trans4map import Trans4MapOutput

__all__ = ["Frames", "TopDownMapper", "require"]

Frames = Mapping[str, Tensor]
"""``rgb`` (B, T, 3, H, W), ``depth`` (B, T, H, W) metres, ``pose`` (B, T, 4, 4) and, for label
projection, ``semantic`` (B, T, H, W) integer labels."""


def require(frames: Frames, key: str, what: str) -> Tensor:
    """``frames[key]``, or a ValueError naming the missing key (``what`` it holds) and the keys there are."""
    if key not in frames:
        raise ValueError(f"the frames have no '{key}' ({what}); they hold {sorted(frames)}.")
    return frames[key]


class TopDownMapper(nn.Module):
    """Base of the pipelines that fuse per-pixel values top-down (:class:`TopDownFusion`) and decode the map.

    Subclasses give :meth:`pixel_values` (what each pixel carries) and :meth:`decode` (fused map -> logits).

    Args:
        projector: map size (of training crops), resolution, ceiling margin and camera model.
        vote_classes: labels counted per cell (label-histogram fusion), or None.
    """

    def __init__(self, projector: MapProjector, vote_classes: int | None = None) -> None:
        super().__init__()
        if not isinstance(projector, MapProjector):
            raise ValueError(
                f"{type(self).__name__} fuses pixels by the max-height rule and takes a MapProjector, not "
                f"{type(projector).__name__}: use model/projector=maxh (the soft projector is for "
                "model=trans4map and model=smnet)"
            )
        self.projector = projector
        self.vote_classes = vote_classes

    @property
    def map_size(self) -> tuple[int, int]:
        """(Hm, Wm) of the maps :meth:`forward` predicts, in cells."""
        return tuple(self.projector.map_size)

    def pixel_values(self, frames: Frames) -> tuple[Tensor, Tensor | None]:
        """(values (B, T, K, H, W), voting labels (B, T, H, W) or None) of a chunk of frames."""
        raise NotImplementedError

    def decode(self, fused: TopDownFusion) -> Tensor:
        """(B, num_classes, Hm, Wm) logits of a fused map."""
        raise NotImplementedError

    def forward(self, frames: Frames, intrinsics: Tensor, world_shift: Tensor) -> Trans4MapOutput:
        """Map a batch of frame sequences onto the crop map.

        Args:
            frames: see :data:`Frames`.
            intrinsics: (3, 3) or (B, 3, 3) pixels.
            world_shift: (B, 3) metres, world [x, y, z] of map cell (0, 0).

        Returns:
            :class:`Trans4MapOutput` with logits (B, num_classes, Hm, Wm) and observed (B, Hm, Wm).
        """
        return self._map([frames], self.map_size, intrinsics, world_shift)

    @torch.no_grad()
    def infer_tour(
        self,
        chunks: Sequence[Frames],
        map_size: Sequence[int],
        intrinsics: Tensor | None = None,
        world_shift: Tensor | None = None,
    ) -> Trans4MapOutput:
        """A whole tour streamed chunk by chunk onto a map of ``map_size`` cells (e.g. a floor), as
        :meth:`Trans4Map.infer_tour <t4m.models.trans4map.Trans4Map.infer_tour>`; chunks need depth and
        pose (and what :meth:`pixel_values` reads)."""
        if len(chunks) == 0:
            raise ValueError("infer_tour needs at least one chunk of frames")
        if intrinsics is None or world_shift is None:
            raise ValueError("infer_tour needs intrinsics and world_shift to project the frames")
        return self._map(chunks, (int(map_size[0]), int(map_size[1])), intrinsics, world_shift)

    def _map(
        self, chunks: Sequence[Frames], map_size: Sequence[int], intrinsics: Tensor, world_shift: Tensor
    ) -> Trans4MapOutput:
        fused = TopDownFusion(
            map_size,
            self.projector.resolution,
            self.projector.ceiling_margin,
            self.vote_classes,
            self.projector.camera,
        )
        for k in range(len(chunks)):
            chunk = chunks[k]
            depth = require(chunk, "depth", "z-depth (B, T, H, W) in metres")
            pose = require(chunk, "pose", "camera-to-world (B, T, 4, 4)")
            values, labels = self.pixel_values(chunk)
            fused.add(values, depth, intrinsics, pose, world_shift, labels)
        return Trans4MapOutput(logits=self.decode(fused), observed=fused.observed)
