"""Proj. -> Seg. (the paper's Fig. 2 (a)): the frames' RGB and height projected into a top-down image, then a
2D segmenter."""

from __future__ import annotations

import torch
from torch import Tensor

from t4m.constants import CAMERA_HEIGHT
from t4m.geometry import MapProjector
from t4m.models.baselines.fusion import TopDownFusion
from t4m.models.baselines.mapper import Frames, TopDownMapper, require
from t4m.models.baselines.segmenter import Segmenter

__all__ = ["ProjSeg"]


class ProjSeg(TopDownMapper):
    """Proj. -> Seg.: the frames' RGB and height projected into a top-down image, then a 2D segmenter.

    Each cell takes the RGB of its highest point over all frames (the max-height rule) and that point's
    height above the floor (world Y - camera Y + the 1.25 m camera height), 0 where unobserved. The
    segmenter reads the image as RGB and, when RGB-D, the height map in its depth branch (metres,
    normalised like depth).

    Args:
        segmenter: (B, 1, 3, Hm, Wm) top-down images [+ (B, 1, Hm, Wm) heights] -> logits.
        projector: map size, resolution, ceiling margin.
        camera_height: metres of the camera above the floor.
    """

    def __init__(
        self, segmenter: Segmenter, projector: MapProjector, camera_height: float = CAMERA_HEIGHT
    ) -> None:
        super().__init__(projector)
        self.segmenter = segmenter
        self.camera_height = float(camera_height)

    def pixel_values(self, frames: Frames) -> tuple[Tensor, Tensor | None]:
        rgb = require(frames, "rgb", "RGB frames (B, T, 3, H, W)").float()
        pose = frames["pose"].to(rgb.dtype)
        camera_y = pose[:, :, 1, 3][:, :, None, None, None].expand(-1, -1, 1, *rgb.shape[-2:])
        return torch.cat([rgb, camera_y], dim=2), None

    def top_down(self, fused: TopDownFusion) -> tuple[Tensor, Tensor]:
        """(image (B, 3, Hm, Wm) in [0, 255], height above the floor (B, Hm, Wm) metres, 0 unobserved)."""
        payload = fused.payload
        above = fused.height - payload[:, 3] + self.camera_height
        return payload[:, :3], torch.where(fused.observed, above, torch.zeros_like(above))

    def decode(self, fused: TopDownFusion) -> Tensor:
        image, height = self.top_down(fused)
        depth = height[:, None] if self.segmenter.uses_depth else None
        return self.segmenter(image[:, None], depth)[:, 0]
