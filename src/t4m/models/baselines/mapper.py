"""The paper's two-stage mapping pipelines (Fig. 2 (a), (b) and the Seg. GT -> Proj. upper bound) as modules
with the interface of :class:`~t4m.models.trans4map.Trans4Map`'s whole-floor side.

Each maps a dict of frames ``{"rgb" (B, T, 3, H, W), "depth" (B, T, H, W) metres, "pose" (B, T, 4, 4),
"semantic" (B, T, H, W) labels}`` (a training batch or a tour chunk) onto the map and returns a
:class:`~t4m.models.trans4map.Trans4MapOutput` (logits (B, C, Hm, Wm), observed (B, Hm, Wm)), so the same
metrics, losses and whole-floor evaluation (:mod:`t4m.evaluation`, through :meth:`infer_tour`) serve them:

- :class:`LabelProjection`: per-pixel labels projected top-down (the frames' ground truth: Seg. GT -> Proj.);
  its logits are the one-hot labels;
- :class:`SegmentThenProject`: an egocentric :class:`~t4m.models.pipelines.segmenter.Segmenter`, then its
  labels projected (Seg. -> Proj.; ``fusion="vote"`` for label-histogram fusion);
- :class:`ProjectThenSegment`: the frames' RGB and height projected into a top-down image, then a 2D
  segmenter (Proj. -> Seg.).

The fourth two-stage pipeline (SMNet's offline features) is a :class:`~t4m.models.trans4map.Trans4Map` whose
encoder is frozen and run once ahead of training (:class:`t4m.training.pipelines.OfflineFeatureTask`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t4m.constants import CAMERA_HEIGHT, NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.models.pipelines.segmenter import Segmenter
from t4m.models.pipelines.topdown import TopDownFusion, check_fusion, check_labels
from t4m.models.trans4map import Trans4MapOutput

__all__ = ["Frames", "LabelProjection", "ProjectThenSegment", "SegmentThenProject", "TopDownMapper"]

Frames = Mapping[str, Tensor]
"""``rgb`` (B, T, 3, H, W), ``depth`` (B, T, H, W) metres, ``pose`` (B, T, 4, 4) and, for label
projection, ``semantic`` (B, T, H, W) integer labels."""


def _require(frames: Frames, key: str, what: str) -> Tensor:
    if key not in frames:
        raise ValueError(f"the frames have no '{key}' ({what}); they hold {sorted(frames)}.")
    return frames[key]


class TopDownMapper(nn.Module):
    """Base of the pipelines that fuse per-pixel values top-down (:class:`TopDownFusion`) and decode the map.

    Subclasses give :meth:`pixel_values` (what each pixel carries) and :meth:`decode` (fused map -> logits).

    Args:
        projector: map size (of training crops), resolution and ceiling margin.
        vote_classes: labels counted per cell (label-histogram fusion), or None.
    """

    def __init__(self, projector: MapProjector, vote_classes: int | None = None) -> None:
        super().__init__()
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
            map_size, self.projector.resolution, self.projector.ceiling_margin, self.vote_classes
        )
        for k in range(len(chunks)):
            chunk = chunks[k]
            depth = _require(chunk, "depth", "z-depth (B, T, H, W) in metres")
            pose = _require(chunk, "pose", "camera-to-world (B, T, 4, 4)")
            values, labels = self.pixel_values(chunk)
            fused.add(values, depth, intrinsics, pose, world_shift, labels)
        return Trans4MapOutput(logits=self.decode(fused), observed=fused.observed)


class LabelProjection(TopDownMapper):
    """Per-pixel labels (``frames["semantic"]``) projected onto the map: Seg. GT -> Proj. with the frames'
    ground truth, and the second stage of Seg. -> Proj.

    Args:
        projector: map size, resolution, ceiling margin.
        num_classes: label set size.
        fusion: ``"winner"`` (the highest point's label) or ``"vote"`` (the most frequent label of the
            cell's points), see :mod:`t4m.models.pipelines.topdown`.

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
        labels = _require(
            frames, "semantic", "per-pixel labels (B, T, H, W); the crop or tour files need them"
        )
        check_labels(labels, self.num_classes)
        return labels[:, :, None], labels if self.fusion == "vote" else None

    def decode(self, fused: TopDownFusion) -> Tensor:
        return F.one_hot(fused.labels(self.fusion), self.num_classes).permute(0, 3, 1, 2).float()


class SegmentThenProject(nn.Module):
    """Seg. -> Proj.: segment every frame with an egocentric :class:`Segmenter`, project its labels.

    Args:
        segmenter: frames -> per-pixel logits.
        projection: the label projection of the segmenter's argmax labels (its fusion: winner or vote).
    """

    def __init__(self, segmenter: Segmenter, projection: LabelProjection) -> None:
        super().__init__()
        self.segmenter = segmenter
        self.projection = projection

    @property
    def projector(self) -> MapProjector:
        return self.projection.projector

    def segment(self, frames: Frames) -> Tensor:
        """(B, T, num_classes, H, W) per-pixel logits of the frames."""
        depth = frames.get("depth") if self.segmenter.uses_depth else None
        return self.segmenter(_require(frames, "rgb", "RGB frames (B, T, 3, H, W)"), depth)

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

    def __init__(self, pipeline: SegmentThenProject, chunks: Sequence[Frames]) -> None:
        self.pipeline = pipeline
        self.chunks = chunks

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, k: int) -> dict[str, Tensor]:  # type: ignore[override]
        chunk = self.chunks[k]
        return {**chunk, "semantic": self.pipeline.segment(chunk).argmax(2)}


class ProjectThenSegment(TopDownMapper):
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
        rgb = _require(frames, "rgb", "RGB frames (B, T, 3, H, W)").float()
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
