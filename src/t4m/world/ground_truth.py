"""Ground-truth top-down semantic maps of a scene, their crop placement and observed masks.

A cell gets the label of the highest non-ceiling box that has surface points in the cell (box tops
rasterised analytically, with the cell rule of docs/conventions.md: ``col = round((X - shift_x) / res)``,
``row = round((Z - shift_z) / res)``, so a box covers the cells ``round((lo - shift) / res) ..
round((hi - shift) / res)`` on each axis, as a projected mesh would); floor, walls and clutter are void, as is
a cell that no box covers.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from t4m.constants import CEILING_MARGIN
from t4m.geometry import project_to_map, top_down_labels
from t4m.world.scene import Scene

__all__ = ["crop_world_shift", "labelled_y_min", "observed_mask", "projected_labels", "topdown_labels"]


def _box_cells(
    scene: Scene, world_shift: torch.Tensor, resolution: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Non-ceiling boxes' first and last column and row by the cell rule (``(B,)`` float64 each), and which
    boxes these are (``(N,)`` bool over the scene's boxes)."""
    shift = world_shift.to(torch.float64)
    keep = ~scene.ceiling
    lo, hi = scene.lo[keep].to(torch.float64), scene.hi[keep].to(torch.float64)
    col_lo, col_hi = (
        torch.round((lo[:, 0] - shift[0]) / resolution),
        torch.round((hi[:, 0] - shift[0]) / resolution),
    )
    row_lo, row_hi = (
        torch.round((lo[:, 2] - shift[2]) / resolution),
        torch.round((hi[:, 2] - shift[2]) / resolution),
    )
    return col_lo, col_hi, row_lo, row_hi, keep


def topdown_labels(
    scene: Scene,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    cells_per_chunk: int = 8192,
) -> torch.Tensor:
    """Label of the highest non-ceiling surface over every cell of a map crop (box-top rasterisation).

    Args:
        scene: the scene.
        world_shift: ``(3,)`` metres, world ``[x, y, z]`` of cell (0, 0) (y ignored).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell.
        cells_per_chunk: cells tested against all boxes at once.

    Returns:
        ``(Hm, Wm)`` long labels (0 = void).
    """
    if tuple(world_shift.shape) != (3,):
        raise ValueError(f"world_shift must have shape (3,), got {tuple(world_shift.shape)}")
    rows, cols = int(map_size[0]), int(map_size[1])
    # Cells a box's surface points fall into: the rounding rule of t4m.geometry.world_to_cells, per axis.
    col_lo, col_hi, row_lo, row_hi, keep = _box_cells(scene, world_shift, resolution)
    labels, top = scene.label[keep], scene.hi[keep].to(torch.float64)[:, 1]
    row_grid, col_grid = torch.meshgrid(
        torch.arange(rows, dtype=torch.float64), torch.arange(cols, dtype=torch.float64), indexing="ij"
    )
    cells = torch.stack([row_grid.reshape(-1), col_grid.reshape(-1)], dim=-1)  # (Hm*Wm, 2)
    out = torch.zeros(cells.shape[0], dtype=torch.long)
    for start in range(0, cells.shape[0], cells_per_chunk):
        r, c = cells[start : start + cells_per_chunk, 0:1], cells[start : start + cells_per_chunk, 1:2]
        inside = (c >= col_lo) & (c <= col_hi) & (r >= row_lo) & (r <= row_hi)
        height = torch.where(inside, top, torch.full_like(top, float("-inf")))
        best, box = height.max(dim=-1)
        out[start : start + cells_per_chunk] = torch.where(torch.isfinite(best), labels[box], 0)
    return out.reshape(rows, cols)


def labelled_y_min(
    scene: Scene, world_shift: torch.Tensor, map_size: Sequence[int], resolution: float
) -> float:
    """``y_min_value`` of a floor map by SMNet's rule: the lowest y of the labelled objects' surface points on
    the map (here the bottoms of the non-ceiling boxes with a label > 0 and a cell on it), 0.0 when none.

    Args:
        scene: the scene.
        world_shift: ``(3,)`` metres, world ``[x, y, z]`` of cell (0, 0) (y ignored).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell.
    """
    if tuple(world_shift.shape) != (3,):
        raise ValueError(f"world_shift must have shape (3,), got {tuple(world_shift.shape)}")
    col_lo, col_hi, row_lo, row_hi, keep = _box_cells(scene, world_shift, resolution)
    on_map = (col_hi >= 0) & (col_lo < int(map_size[1])) & (row_hi >= 0) & (row_lo < int(map_size[0]))
    bottoms = scene.lo[keep][:, 1][on_map & (scene.label[keep] > 0)]
    return float(bottoms.min()) if len(bottoms) else 0.0


def crop_world_shift(
    positions: torch.Tensor,
    yaw: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    ahead: float = 0.4,
    jitter: float = 0.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """World shift of a crop centred a bit ahead of the mean camera position.

    Args:
        positions: ``(T, 3)`` camera centres in metres.
        yaw: ``(T,)`` headings in radians (optical axis ``(sin yaw, 0, cos yaw)``).
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell.
        ahead: how far ahead of the mean position the crop centre lies, as a share of the crop extent.
        jitter: maximum random offset of the centre in metres (uniform per axis; needs ``generator``).
        generator: randomness of the jitter.

    Returns:
        ``(3,)`` float64 ``[x, 0, z]`` world position of cell (0, 0), metres.
    """
    rows, cols = int(map_size[0]), int(map_size[1])
    mean = positions.to(torch.float64).mean(dim=0)
    heading = torch.stack([torch.sin(yaw), torch.cos(yaw)], dim=-1).to(torch.float64).mean(dim=0)
    heading = heading / heading.norm().clamp_min(1e-6)
    extent = min(rows, cols) * resolution
    centre = torch.stack([mean[0], mean[2]]) + ahead * extent * heading
    if jitter > 0 and generator is not None:
        centre = centre + jitter * (2.0 * torch.rand(2, generator=generator, dtype=torch.float64) - 1.0)
    half = torch.tensor([(cols - 1) / 2.0, (rows - 1) / 2.0], dtype=torch.float64) * resolution
    corner = centre - half
    return torch.stack([corner[0], torch.zeros((), dtype=torch.float64), corner[1]])


def observed_mask(
    depth: torch.Tensor,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    ceiling_margin: float = CEILING_MARGIN,
    camera: str = "pinhole",
) -> torch.Tensor:
    """Cells hit by at least one inlier pixel of the frames (t4m.geometry.project_to_map).

    Args:
        depth: ``(T, H, W)`` metres (0 = none): z-depth, or the range along the ray for panoramas.
        pose: ``(T, 4, 4)`` camera-to-world matrices.
        intrinsics: ``(3, 3)`` pixels (not read for panoramas).
        world_shift: ``(3,)`` metres.
        map_size: ``(Hm, Wm)`` cells.
        resolution: metres per cell.
        ceiling_margin: metres above the camera beyond which points are ceiling outliers.
        camera: the frames' camera model, ``"pinhole"`` or ``"equirect"``.

    Returns:
        ``(Hm, Wm)`` bool.
    """
    projection = project_to_map(
        depth[None],
        intrinsics,
        pose[None],
        world_shift[None].to(torch.float32),
        map_size,
        resolution,
        ceiling_margin,
        camera,
    )
    return projection.observed[0]


def projected_labels(
    label: torch.Tensor,
    depth: torch.Tensor,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    ceiling_margin: float = CEILING_MARGIN,
    camera: str = "pinhole",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Seg GT -> Proj: per-pixel labels projected to the map (highest inlier point per cell, all frames).

    Args:
        label: ``(T, H, W)`` integer labels per pixel.
        depth, pose, intrinsics, world_shift, map_size, resolution, ceiling_margin, camera: as in
            :func:`observed_mask`.

    Returns:
        labels ``(Hm, Wm)`` long (0 where unobserved) and observed ``(Hm, Wm)`` bool.
    """
    shift = world_shift[None].to(torch.float32)
    projection = project_to_map(
        depth[None], intrinsics, pose[None], shift, map_size, resolution, ceiling_margin, camera
    )
    flat = top_down_labels(projection.points, projection.inlier, label[None], shift, map_size, resolution)
    rows, cols = int(map_size[0]), int(map_size[1])
    observed = flat[0] >= 0
    return flat[0].clamp_min(0).reshape(rows, cols), observed.reshape(rows, cols)
