"""Top-down fusion of per-pixel values over frames: what the two-stage baselines project instead of features.

Every frame's pixels are projected with depth and pose (:func:`t4m.geometry.project_to_map`: the published
outlier rules) and fused per map cell over all frames in one of two ways:

- ``winner``: the point with the greatest height over all frames of the cell (the max-height rule of
  :func:`t4m.geometry.top_down_winners`, ties to the latest frame) gives the cell its value: a label
  (Seg. -> Proj.), or its RGB and height (Proj. -> Seg.);
- ``vote`` (labels only): every inlier point of every frame votes for its label in its cell and the most
  frequent label wins (label-histogram fusion, as semantic SLAM fuses labels per voxel; ties go to the
  winner's label).

:class:`TopDownFusion` takes the frames chunk by chunk, so a whole-floor tour never needs all its frames at
once; one chunk with all frames gives the same result.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from t4m.geometry import MapProjector, check_shape, top_down_winners, world_to_cells

__all__ = ["FUSIONS", "TopDownFusion", "check_fusion", "check_labels"]

FUSIONS: tuple[str, ...] = ("winner", "vote")
"""How per-pixel labels are fused per cell: the highest point's label, or a vote of all points."""


def check_fusion(fusion: str) -> str:
    """``fusion`` if it is one of :data:`FUSIONS`, else a ValueError naming them."""
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {FUSIONS} (model.fusion), got {fusion!r}.")
    return fusion


def check_labels(labels: Tensor, num_classes: int) -> Tensor:
    """``labels`` if they are integers in [0, num_classes), else a ValueError saying what they are."""
    if labels.is_floating_point() or labels.dtype == torch.bool:
        raise ValueError(f"labels must be an integer tensor, got {labels.dtype}.")
    if labels.numel() and not (int(labels.min()) >= 0 and int(labels.max()) < num_classes):
        raise ValueError(
            f"labels must lie in [0, {num_classes}), got [{int(labels.min())}, {int(labels.max())}]."
        )
    return labels


class TopDownFusion:
    """Streaming top-down fusion of per-pixel values onto one map (see the module docstring).

    Args:
        map_size: (Hm, Wm) cells.
        resolution: metres per cell.
        ceiling_margin: metres above the camera beyond which points are ceiling outliers.
        num_classes: count a label histogram per cell (for ``vote``) over this many labels; None: none.
        camera: the frames' camera model, ``"pinhole"`` or ``"equirect"`` (panoramas, range depth).

    After :meth:`add`, :attr:`payload` (B, K, Hm, Wm) holds each cell's winner values (0 where no point
    fell), :attr:`height` (B, Hm, Wm) the winner's world height Y in metres (-inf there), :attr:`observed`
    (B, Hm, Wm) bool the cells some inlier hit, and :attr:`votes` (B, num_classes, Hm, Wm) int32 the label
    counts.
    """

    def __init__(
        self,
        map_size: Sequence[int],
        resolution: float,
        ceiling_margin: float,
        num_classes: int | None = None,
        camera: str = "pinhole",
    ) -> None:
        self.projector = MapProjector(map_size, resolution, ceiling_margin, camera)
        self.map_size = self.projector.map_size
        self.resolution = self.projector.resolution
        self.num_classes = num_classes
        self._payload: Tensor | None = None
        self._height: Tensor | None = None
        self._votes: Tensor | None = None

    def add(
        self,
        values: Tensor,
        depth: Tensor,
        intrinsics: Tensor,
        pose: Tensor,
        world_shift: Tensor,
        labels: Tensor | None = None,
    ) -> None:
        """Fuse one chunk of frames into the map.

        Args:
            values: (B, t, K, H, W) per-pixel payload (any dtype), e.g. labels (K = 1) or RGB + height.
            depth: (B, t, H, W) z-depth in metres (0 = none; the range along the ray for panoramas).
            intrinsics: (3, 3) or (B, 3, 3) pixels (not read for panoramas).
            pose: (B, t, 4, 4) OpenCV camera-to-world.
            world_shift: (B, 3) metres, world [x, y, z] of map cell (0, 0).
            labels: (B, t, H, W) integer labels in [0, num_classes) that vote, when ``num_classes`` is set.
        """
        sizes = check_shape(depth, ("B", "T", "H", "W"), "depth", hint="z-depth in metres, one map per frame")
        batch = sizes["B"]
        check_shape(
            values, (batch, sizes["T"], "K", sizes["H"], sizes["W"]), "values", hint="per-pixel payload"
        )
        projection = self.projector(depth, intrinsics, pose, world_shift)
        winners = top_down_winners(
            projection.points, projection.inlier, world_shift, self.map_size, self.resolution
        )
        found = winners >= 0
        pick = winners.clamp_min(0)
        height = torch.gather(projection.points[..., 1].detach().reshape(batch, -1), 1, pick)
        height = torch.where(found, height, float("-inf"))
        flat = values.transpose(1, 2).reshape(batch, values.shape[2], -1)
        payload = torch.gather(flat, 2, pick[:, None].expand(-1, flat.shape[1], -1))
        payload = torch.where(
            found[:, None], payload, torch.zeros((), dtype=payload.dtype, device=payload.device)
        )
        if self._height is None:
            self._height, self._payload = height, payload
        else:
            later = found & (height >= self._height)  # ties to the later chunk, as to the later frame
            self._height = torch.where(later, height, self._height)
            self._payload = torch.where(later[:, None], payload, self._payload)
        if self.num_classes is not None:
            if labels is None:
                raise ValueError("this fusion counts label votes: pass labels (B, t, H, W) to add().")
            self._add_votes(projection.points, projection.inlier, world_shift, labels)

    def _add_votes(self, points: Tensor, inlier: Tensor, world_shift: Tensor, labels: Tensor) -> None:
        """Count every inlier point's label in its cell."""
        if labels.shape != inlier.shape:
            raise ValueError(
                f"labels must be (B, t, H, W) = {tuple(inlier.shape)}, got {tuple(labels.shape)}."
            )
        classes = int(self.num_classes)
        labels = check_labels(labels, classes).to(inlier.device).long()
        height, width = self.map_size
        rows, cols, inside = world_to_cells(points, world_shift, self.map_size, self.resolution)
        batch = labels.shape[0]
        valid = (inlier & inside).reshape(batch, -1)
        slot = ((rows * width + cols) * classes + labels).reshape(batch, -1)
        slot = torch.where(valid, slot, height * width * classes)  # one dump slot per sample
        counts = torch.zeros(batch, height * width * classes + 1, dtype=torch.int32, device=labels.device)
        counts.scatter_add_(1, slot, valid.to(torch.int32))
        counts = counts[:, :-1].view(batch, height * width, classes).transpose(1, 2)
        self._votes = counts if self._votes is None else self._votes + counts

    def _state(self, value: Tensor | None, what: str) -> Tensor:
        if value is None:
            raise ValueError(f"no frames fused yet: call add() before reading {what}.")
        return value

    @property
    def payload(self) -> Tensor:
        """(B, K, Hm, Wm) values of each cell's highest point (0 where none)."""
        payload = self._state(self._payload, "payload")
        return payload.view(payload.shape[0], payload.shape[1], *self.map_size)

    @property
    def height(self) -> Tensor:
        """(B, Hm, Wm) world height Y (metres) of each cell's highest point, -inf where none."""
        return self._state(self._height, "height").view(-1, *self.map_size)

    @property
    def observed(self) -> Tensor:
        """(B, Hm, Wm) bool, some inlier point fell in the cell."""
        return torch.isfinite(self.height)

    @property
    def votes(self) -> Tensor:
        """(B, num_classes, Hm, Wm) int32 label counts of all inlier points per cell."""
        votes = self._state(self._votes, "votes (fusion with num_classes)")
        return votes.reshape(votes.shape[0], votes.shape[1], *self.map_size)

    def labels(self, fusion: str) -> Tensor:
        """(B, Hm, Wm) long label per cell by ``fusion``, from a label payload (K = 1); 0 where unobserved.

        ``vote``: the most frequent label of the cell's points, ties to the winner's label.
        """
        winner = self.payload[:, 0].long()
        if check_fusion(fusion) == "winner":
            return winner
        votes = self.votes.long()
        bonus = torch.zeros_like(votes).scatter_(1, winner[:, None].clamp(0, votes.shape[1] - 1), 1)
        return (2 * votes + bonus).argmax(dim=1)
