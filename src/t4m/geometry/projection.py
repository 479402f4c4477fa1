"""Egocentric depth -> world points -> allocentric map cells, with max-height winners per cell.

Conventions (docs/conventions.md, "Frames" and "Map cells"):

- Camera frame is OpenCV (x right, y down, z forward). Pixel ``(u, v)`` (column, row) has its centre at
  ``(u + 0.5, v + 0.5)``: its ray is ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)``. kornia puts pixel
  centres at integer coordinates, so the pixel grid handed to kornia here is shifted by +0.5 explicitly.
- Depth is z-depth in metres, 0 = no depth. Poses are camera-to-world ``(4, 4)`` matrices; the world is y-up.
- ``camera="equirect"`` (360-degree panoramas, :mod:`t4m.geometry.equirect`) unprojects each pixel along its
  longitude/latitude ray instead, with depth the range along the ray; intrinsics are then checked for
  shape but not read.
- Map cell of a world point: ``col = round((X - shift_x) / res)``, ``row = round((Z - shift_z) / res)``,
  ``flat = row * Wm + col`` (``torch.round``: halves round to even).
- Pixel flat index: ``v * W + u`` over all pixels of the frame.
- A pixel is an outlier when depth == 0, its cell is outside the map, or ``Y > camera_Y + ceiling_margin``.
  Among a frame's inliers in one cell the one with the greatest ``Y`` wins; ties: the highest pixel index.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from kornia.geometry.camera import unproject_points
from kornia.geometry.linalg import transform_points
from torch import nn

from t4m.constants import CEILING_MARGIN, MAP_RESOLUTION
from t4m.geometry.checks import (
    check_depth,
    check_dim_match,
    check_intrinsics,
    check_map_size,
    check_number,
    check_positive,
    check_rigid_pose,
    check_shape,
    check_tensor,
    checks_values,
)
from t4m.geometry.equirect import CameraModel, _equirect_unproject, check_camera

__all__ = [
    "MapProjection",
    "MapProjector",
    "camera_to_world",
    "depth_to_camera_points",
    "depth_to_world_points",
    "project_to_map",
    "top_down_labels",
    "top_down_winners",
    "world_to_cells",
]


class MapProjection(NamedTuple):
    """Result of :func:`project_to_map`.

    Attributes:
        indices: ``(B, T, Hm*Wm)`` long, flat pixel index ``v * W + u`` of the winning pixel of each cell per
            frame, -1 where no inlier of that frame falls in the cell.
        observed: ``(B, Hm, Wm)`` bool, some frame has a winner in the cell.
        points: ``(B, T, H, W, 3)`` world points in metres, differentiable w.r.t. depth, intrinsics and pose.
        inlier: ``(B, T, H, W)`` bool, not (depth == 0 or cell outside the map or above the ceiling clip).
    """

    indices: torch.Tensor
    observed: torch.Tensor
    points: torch.Tensor
    inlier: torch.Tensor


def _pixel_centres(height: int, width: int, like: torch.Tensor) -> torch.Tensor:
    """``(H, W, 2)`` pixel-centre coordinates ``(u + 0.5, v + 0.5)`` on the device and dtype of ``like``."""
    v, u = torch.meshgrid(
        torch.arange(height, device=like.device, dtype=like.dtype),
        torch.arange(width, device=like.device, dtype=like.dtype),
        indexing="ij",
    )
    return torch.stack([u, v], dim=-1) + 0.5


def _check_frame_depth(depth: torch.Tensor, frames: tuple[str, ...] = ("B", "T")) -> dict[str, int]:
    """Check depth ``(*frames, H, W)`` metres (shape, then values); -> the named sizes."""
    sizes = check_shape(depth, (*frames, "H", "W"), "depth", hint="z-depth in metres, one map per frame")
    check_depth(depth)
    return sizes


def _check_pose(
    pose: torch.Tensor, sizes: dict[str, int], ref_name: str, frames: tuple[str, ...] = ("B", "T")
) -> None:
    """Check camera-to-world poses ``(*frames, 4, 4)``: the frame sizes ``ref_name``'s (``sizes``), finite,
    rigid."""
    check_shape(pose, (*frames, 4, 4), "pose", hint="one camera-to-world 4x4 matrix per frame")
    for dim, symbol in enumerate(frames):
        check_dim_match(symbol, "pose", pose.shape[dim], ref_name, sizes[symbol])
    if checks_values(pose) and not bool(torch.isfinite(pose).all()):
        raise ValueError("pose must be finite, got NaN or infinite entries")
    check_rigid_pose(pose)


def _geometry_dtype(x: torch.Tensor) -> torch.dtype:
    """float32, or float64 for float64 input: the geometry never runs in half precision."""
    return torch.promote_types(x.dtype, torch.float32)


def _unproject(
    depth: torch.Tensor, intrinsics: torch.Tensor, pixels: torch.Tensor | None = None
) -> torch.Tensor:
    """Unchecked :func:`depth_to_camera_points`; ``intrinsics`` already ``(B or 1, 3, 3)``. ``pixels``:
    ``(H, W, 2)`` image coordinates ``(x, y)`` of depth's samples, default every pixel's centre."""
    depth = depth.to(_geometry_dtype(depth))
    intrinsics = intrinsics.to(device=depth.device, dtype=depth.dtype)
    if pixels is None:
        pixels = _pixel_centres(depth.shape[-2], depth.shape[-1], depth)
    pixels = pixels.to(device=depth.device, dtype=depth.dtype)[None, None]  # (1, 1, H, W, 2)
    with torch.autocast(depth.device.type, enabled=False):
        return unproject_points(pixels, depth[..., None], intrinsics[:, None, None, None])


def _camera_points(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    camera: str,
    pixels: torch.Tensor | None = None,
    image_size: tuple[int, int] | None = None,
) -> torch.Tensor:
    """Unchecked camera-frame points ``(..., h, w, 3)`` of depth ``(B or N, T or 1, h, w)`` metres under the
    camera model: :func:`_unproject` (pinhole, z-depth) or the equirectangular unprojection of range depth
    (``intrinsics`` unread) at ``pixels`` of an ``image_size`` panorama (default: depth's own pixels)."""
    if camera == "equirect":
        size = (depth.shape[-2], depth.shape[-1]) if image_size is None else image_size
        return _equirect_unproject(depth.to(_geometry_dtype(depth)), size, pixels)
    return _unproject(depth, intrinsics, pixels)


def _transform(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Unchecked :func:`camera_to_world`, with autocast off: a bf16 matrix product would round coordinates
    12 m from the origin to steps of 6 cm, three 2 cm cells."""
    batch, frames = points.shape[:2]
    points = points.to(_geometry_dtype(points))
    with torch.autocast(points.device.type, enabled=False):
        world = transform_points(
            pose.to(device=points.device, dtype=points.dtype), points.reshape(batch, frames, -1, 3)
        )
    return world.reshape(points.shape)


def depth_to_camera_points(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Unproject z-depth maps to OpenCV camera-frame points (pixel centres at ``(u + 0.5, v + 0.5)``).

    Args:
        depth: ``(B, T, H, W)`` z-depth in metres, finite, >= 0 (0 = no depth, gives the camera centre).
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pinhole matrices in pixels; cast to the dtype of ``depth``
            (float32 for half-precision depth; the geometry runs in float32 outside autocast).

    Returns:
        ``(B, T, H, W, 3)`` points ``(x, y, z)`` in metres, camera frame; ``z == depth``.
    """
    sizes = _check_frame_depth(depth)
    return _unproject(depth, check_intrinsics(intrinsics, sizes["B"]))


def camera_to_world(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Move camera-frame points to the world frame (kornia ``transform_points``).

    Args:
        points: ``(B, T, H, W, 3)`` camera-frame points in metres.
        pose: ``(B, T, 4, 4)`` camera-to-world matrices (metres); cast to the dtype of ``points`` (float32
            for half-precision points; the product runs in float32 outside autocast).

    Returns:
        ``(B, T, H, W, 3)`` world points in metres.
    """
    sizes = check_shape(points, ("B", "T", "H", "W", 3), "points", hint="camera-frame points in metres")
    _check_pose(pose, sizes, "points")
    return _transform(points, pose)


def depth_to_world_points(depth: torch.Tensor, intrinsics: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """World points of every pixel: :func:`depth_to_camera_points` then :func:`camera_to_world`.

    Args:
        depth: ``(B, T, H, W)`` z-depth in metres (0 = no depth).
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pixels.
        pose: ``(B, T, 4, 4)`` camera-to-world matrices (metres).

    Returns:
        ``(B, T, H, W, 3)`` world points in metres, differentiable w.r.t. depth, intrinsics and pose.
    """
    sizes = _check_frame_depth(depth)
    _check_pose(pose, sizes, "depth")
    return _transform(_unproject(depth, check_intrinsics(intrinsics, sizes["B"])), pose)


def world_to_cells(
    points: torch.Tensor, world_shift: torch.Tensor, map_size: Sequence[int], resolution: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Map cells of world points: ``col = round((X - shift_x) / res)``, ``row = round((Z - shift_z) / res)``.

    Args:
        points: ``(B, ..., 3)`` world points ``(X, Y, Z)`` in metres (y-up), finite.
        world_shift: ``(B, 3)`` metres, world position ``[x, y, z]`` of cell (0, 0) (y ignored).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell, > 0.

    Returns:
        rows ``(B, ...)`` long, cols ``(B, ...)`` long (cells, unclipped), and inside ``(B, ...)`` bool:
        ``0 <= row < Hm`` and ``0 <= col < Wm``.
    """
    check_shape(points, ("...", 3), "points", hint="world points (B, ..., 3) in metres")
    if points.ndim < 2:
        raise ValueError(f"points must have shape (B, ..., 3), got {tuple(points.shape)}")
    check_shape(world_shift, ("B", 3), "world_shift", hint="world position [x, y, z] of cell (0, 0), metres")
    check_dim_match("B", "world_shift", world_shift.shape[0], "points", points.shape[0])
    height, width = check_map_size(map_size)
    resolution = check_positive(resolution, "resolution")
    shift = world_shift.to(device=points.device, dtype=points.dtype)
    shift = shift.reshape(shift.shape[0], *([1] * (points.ndim - 2)), 3)
    with torch.no_grad():
        cells = torch.round((points - shift) / resolution)
        # Clamp before the cast so far-away points cannot overflow int64; clamped values stay outside the map.
        limit = float(max(height, width) + 1)
        cells = cells.clamp(-limit, limit).long()
    rows, cols = cells[..., 2], cells[..., 0]
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    return rows, cols, inside


def _highest_per_cell(
    heights: torch.Tensor, cells: torch.Tensor, valid: torch.Tensor, num_cells: int
) -> torch.Tensor:
    """Index of the highest valid element per cell, for N independent groups at once.

    Args:
        heights: ``(N, P)`` float heights (metres) of the P elements of each group.
        cells: ``(N, P)`` long flat cell index in ``[0, num_cells)`` where ``valid``.
        valid: ``(N, P)`` bool; invalid elements never win.
        num_cells: cells per group.

    Returns:
        ``(N, num_cells)`` long, index in ``[0, P)`` of the element with the greatest height in each cell
        (ties: the highest index), -1 for cells without a valid element.
    """
    groups, count = heights.shape
    heights = heights.detach()
    dump = groups * num_cells  # one extra slot collects every invalid element
    offsets = torch.arange(groups, device=cells.device)[:, None] * num_cells
    target = torch.where(valid, cells + offsets, dump).reshape(-1)
    cell_max = torch.full((dump + 1,), float("-inf"), device=heights.device, dtype=heights.dtype)
    cell_max = cell_max.scatter_reduce(0, target, heights.reshape(-1), reduce="amax", include_self=False)
    element = torch.arange(count, device=cells.device).expand(groups, count).reshape(-1)
    is_top = valid.reshape(-1) & (heights.reshape(-1) == cell_max[target])
    candidate = torch.where(is_top, element, -1)
    winner = torch.full((dump + 1,), -1, device=cells.device, dtype=torch.long)
    winner = winner.scatter_reduce(0, target, candidate, reduce="amax", include_self=False)
    return winner[:dump].reshape(groups, num_cells)


def _inliers(
    depth: torch.Tensor, points: torch.Tensor, pose: torch.Tensor, inside: torch.Tensor, ceiling_margin: float
) -> torch.Tensor:
    """``(B, T, H, W)`` bool: depth > 0, cell ``inside`` the map and ``Y <= camera_Y + ceiling_margin``
    (depth ``(B, T, H, W)`` metres, points ``(B, T, H, W, 3)`` world metres, pose ``(B, T, 4, 4)``)."""
    camera_y = pose[..., 1, 3].detach().to(device=points.device, dtype=points.dtype)[..., None, None]
    return (depth > 0) & inside & (points[..., 1].detach() <= camera_y + ceiling_margin)


def project_to_map(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float = MAP_RESOLUTION,
    ceiling_margin: float = CEILING_MARGIN,
    camera: CameraModel = "pinhole",
) -> MapProjection:
    """Project every frame's pixels to the map and pick each cell's max-height winner per frame.

    Vectorised over batch and frames (one scatter for all of them).

    Args:
        depth: ``(B, T, H, W)`` metres, finite, >= 0 (0 = no depth): z-depth for the pinhole camera, the
            range along the pixel's ray for the equirectangular one.
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pinhole matrices in pixels (not read for ``equirect``).
        pose: ``(B, T, 4, 4)`` OpenCV camera-to-world matrices (metres).
        world_shift: ``(B, 3)`` metres, world ``[x, y, z]`` of map cell (0, 0) (y ignored).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell, > 0.
        ceiling_margin: metres; points with ``Y > camera_Y + ceiling_margin`` are outliers
            (``camera_Y = pose[..., 1, 3]``).
        camera: ``"pinhole"`` or ``"equirect"`` (360-degree panoramas, :mod:`t4m.geometry.equirect`).

    Returns:
        :class:`MapProjection`: indices ``(B, T, Hm*Wm)``, observed ``(B, Hm, Wm)``,
        points ``(B, T, H, W, 3)``, inlier ``(B, T, H, W)``.
    """
    sizes = _check_frame_depth(depth)
    _check_pose(pose, sizes, "depth")
    intrinsics = check_intrinsics(intrinsics, sizes["B"])
    height, width = check_map_size(map_size)
    ceiling_margin = check_number(ceiling_margin, "ceiling_margin")
    camera = check_camera(camera)
    batch, frames, image_h, image_w = sizes["B"], sizes["T"], sizes["H"], sizes["W"]
    points = _transform(_camera_points(depth, intrinsics, camera), pose)
    rows, cols, inside = world_to_cells(points, world_shift, (height, width), resolution)
    inlier = _inliers(depth, points, pose, inside, ceiling_margin)
    winners = _highest_per_cell(
        points[..., 1].reshape(batch * frames, image_h * image_w),
        (rows * width + cols).reshape(batch * frames, image_h * image_w),
        inlier.reshape(batch * frames, image_h * image_w),
        height * width,
    )
    indices = winners.reshape(batch, frames, height * width)
    observed = (indices >= 0).any(dim=1).reshape(batch, height, width)
    return MapProjection(indices=indices, observed=observed, points=points, inlier=inlier)


def top_down_winners(
    points: torch.Tensor,
    inlier: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float = MAP_RESOLUTION,
) -> torch.Tensor:
    """The highest inlier point over all frames of each sample, per map cell.

    The same max-height rule as :func:`project_to_map`, taken over all ``T * H * W`` points of a sample at
    once (ties: the highest flat index ``(t * H + v) * W + u``, i.e. the latest frame).

    Args:
        points: ``(B, T, H, W, 3)`` world points in metres (e.g. ``MapProjection.points``).
        inlier: ``(B, T, H, W)`` bool (e.g. ``MapProjection.inlier``); points outside the map never count.
        world_shift: ``(B, 3)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell, > 0.

    Returns:
        ``(B, Hm*Wm)`` long flat point index ``(t * H + v) * W + u`` of the winner per cell, -1 where no
        inlier falls.
    """
    sizes = check_shape(points, ("B", "T", "H", "W", 3), "points", hint="world points in metres")
    check_tensor(inlier, "inlier")
    if tuple(inlier.shape) != tuple(points.shape[:-1]):
        raise ValueError(
            f"inlier must have shape (B, T, H, W) = {tuple(points.shape[:-1])} matching points, "
            f"got {tuple(inlier.shape)}"
        )
    if inlier.dtype != torch.bool:
        raise TypeError(f"inlier must be a bool tensor, got dtype {inlier.dtype}")
    height, width = check_map_size(map_size)
    batch = sizes["B"]
    rows, cols, inside = world_to_cells(points, world_shift, (height, width), resolution)
    return _highest_per_cell(
        points[..., 1].reshape(batch, -1),
        (rows * width + cols).reshape(batch, -1),
        (inlier.to(inside.device) & inside).reshape(batch, -1),
        height * width,
    )


def top_down_labels(
    points: torch.Tensor,
    inlier: torch.Tensor,
    labels: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float = MAP_RESOLUTION,
) -> torch.Tensor:
    """Label of the highest inlier point over all frames of each sample, per map cell
    (:func:`top_down_winners`).

    Args:
        points: ``(B, T, H, W, 3)`` world points in metres (e.g. ``MapProjection.points``).
        inlier: ``(B, T, H, W)`` bool (e.g. ``MapProjection.inlier``); points outside the map never count.
        labels: ``(B, T, H, W)`` integer label per pixel.
        world_shift: ``(B, 3)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell, > 0.

    Returns:
        ``(B, Hm*Wm)`` long label of the winning point per cell, -1 where no inlier falls.
    """
    check_tensor(labels, "labels")
    if tuple(labels.shape) != tuple(points.shape[:-1]):
        raise ValueError(
            f"labels must have shape (B, T, H, W) = {tuple(points.shape[:-1])} matching points, "
            f"got {tuple(labels.shape)}"
        )
    if labels.is_floating_point() or labels.is_complex() or labels.dtype == torch.bool:
        raise TypeError(f"labels must be an integer tensor, got dtype {labels.dtype}")
    winners = top_down_winners(points, inlier, world_shift, map_size, resolution)
    flat_labels = labels.to(device=winners.device, dtype=torch.long).reshape(labels.shape[0], -1)
    picked = torch.gather(flat_labels, 1, winners.clamp_min(0))
    return torch.where(winners >= 0, picked, -1)


class MapProjector(nn.Module):
    """:func:`project_to_map` with its map configuration held as module attributes (no parameters).

    Args:
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell, > 0.
        ceiling_margin: metres above the camera beyond which points are ceiling outliers.
        camera: the frames' camera model, ``"pinhole"`` (z-depth, intrinsics) or ``"equirect"`` (360-degree
            panoramas, range depth; the intrinsics passed are not read).
    """

    def __init__(
        self,
        map_size: Sequence[int],
        resolution: float = MAP_RESOLUTION,
        ceiling_margin: float = CEILING_MARGIN,
        camera: CameraModel = "pinhole",
    ) -> None:
        super().__init__()
        self.map_size = check_map_size(map_size)
        self.resolution = check_positive(resolution, "resolution")
        self.ceiling_margin = check_number(ceiling_margin, "ceiling_margin")
        self.camera = check_camera(camera)

    def forward(
        self, depth: torch.Tensor, intrinsics: torch.Tensor, pose: torch.Tensor, world_shift: torch.Tensor
    ) -> MapProjection:
        """As :func:`project_to_map`: depth ``(B, T, H, W)`` metres, intrinsics ``(3, 3)|(B, 3, 3)``,
        pose ``(B, T, 4, 4)``, world_shift ``(B, 3)`` metres -> :class:`MapProjection`."""
        return project_to_map(
            depth,
            intrinsics,
            pose,
            world_shift,
            self.map_size,
            self.resolution,
            self.ceiling_margin,
            self.camera,
        )

    def extra_repr(self) -> str:
        return (
            f"map_size={self.map_size}, resolution={self.resolution}, ceiling_margin={self.ceiling_margin}, "
            f"camera={self.camera!r}"
        )
