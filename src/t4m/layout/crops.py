"""SMNet's training crops: where a crop goes in its floor map, its maxH indices, and its files.

:func:`write_crop` is the one writer of a crop that the procedural fixture (:mod:`t4m.world.mp3d_like`) and
the mesh builders (:mod:`t4m.render.build`) share. It writes the frames, projects them onto the whole-floor
map to place the crop (:func:`place_crop`, SMNet's ``build_crops``), computes the published maxH indices
(:func:`published_maxh`) and returns the crop's ground truth (the floor ground truth's window).

Exactness: every world point is computed from the STORED (float32, depth / 10) frames, as the loaders read
them (:func:`t4m.layout.frames.decode_frames`), with :mod:`t4m.geometry`; the crop's world shift comes from
:func:`t4m.layout.names.floor_crop_shift` like the loader's. The precomputed indices therefore equal the
online projection of a loaded sample exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from t4m.constants import CEILING_MARGIN
from t4m.geometry import depth_to_world_points, project_to_map, smnet_intrinsics, world_to_cells
from t4m.layout.frames import as_stored
from t4m.layout.names import crop_path, floor_crop_shift, maxh_path
from t4m.layout.schema import MASKS_OUTLIERS, MAXH_INDICES, MAXH_OUTLIERS, PROJECTION_INDICES
from t4m.layout.writer import write_frames, write_h5

__all__ = ["CropRecord", "place_crop", "published_maxh", "stored_intrinsics", "write_crop"]


class CropRecord(NamedTuple):
    """What the dataset's index files need of one written crop.

    Attributes:
        name: ``{env}_{k}``.
        dim: ``(min_y, max_y, min_x, max_x)`` cells in the floor map, max inclusive.
        semmap: ``(Hm, Wm)`` int32 ground truth (the floor ground truth's window).
        observed: ``(Hm, Wm)`` bool cells some frame's maxH index hits.
    """

    name: str
    dim: tuple[int, int, int, int]
    semmap: np.ndarray
    observed: np.ndarray


def place_crop(observed: torch.Tensor, crop_size: Sequence[int]) -> tuple[int, int, int, int]:
    """Where a crop goes in its floor map: centred on the observed cells, clipped to the floor.

    SMNet's rule: centre = rounded mean row / column of the observed cells, the window
    ``round(c) - size / 2 .. round(c) + size / 2`` (trimmed to ``size``), shifted back inside the floor.

    Args:
        observed: ``(H, W)`` bool floor cells the crop's frames observe.
        crop_size: ``(Hm, Wm)`` cells, at most ``(H, W)``.

    Returns:
        ``(min_y, max_y, min_x, max_x)`` cells, max inclusive (``info_training_data_crops.json``'s ``dim``).
    """
    height, width = observed.shape
    rows, cols = int(crop_size[0]), int(crop_size[1])
    if rows > height or cols > width:
        raise ValueError(f"a {rows}x{cols} crop does not fit a {height}x{width} floor map")
    ys, xs = torch.nonzero(observed, as_tuple=True)
    centre_y = float(ys.double().mean()) if ys.numel() else (height - 1) / 2.0
    centre_x = float(xs.double().mean()) if xs.numel() else (width - 1) / 2.0
    min_y = min(max(math.floor(round(centre_y) - rows / 2.0 + 0.5), 0), height - rows)
    min_x = min(max(math.floor(round(centre_x) - cols / 2.0 + 0.5), 0), width - cols)
    return min_y, min_y + rows - 1, min_x, min_x + cols - 1


def published_maxh(
    points: torch.Tensor,
    depth: torch.Tensor,
    camera_y: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    ceiling_margin: float = CEILING_MARGIN,
) -> tuple[torch.Tensor, torch.Tensor]:
    """SMNet's maxH indices of a crop: per frame and cell, the rank of the highest inlier pixel.

    The published rules: a pixel's cell is its floor cell minus the crop offset; it is an outlier when it
    has no depth, falls outside the crop or lies above ``camera_y + ceiling_margin``; among a frame's inliers
    in a cell the greatest height ``Y`` wins (ties: the later pixel, as :func:`t4m.geometry.project_to_map`);
    the stored index is the winner's rank among the frame's inlier pixels in row-major order. One
    ``scatter_reduce`` for the heights and one for the ranks, over all frames at once.

    The cell is evaluated as ``round((X - crop_shift_x) / res)`` with ``crop_shift`` = floor shift + offset *
    res (:func:`t4m.layout.names.floor_crop_shift`), which equals ``round((X - floor_shift_x) / res) - min_x``
    in exact arithmetic and is what the online projection computes in float32. SMNet's float32 evaluation
    relative to the floor now and then lands a pixel in the neighbouring cell, enough to break bit-exact
    agreement with the online projection, which t4m's files guarantee.

    Args:
        points: ``(T, H, W, 3)`` world points in metres (a crop file's ``projection_indices``).
        depth: ``(T, H, W)`` metres, 0 = no depth.
        camera_y: ``(T,)`` camera heights in metres (``sensor_positions[:, 1]``).
        world_shift: ``(3,)`` metres, world position of crop cell (0, 0).
        map_size: ``(Hm, Wm)`` crop cells.
        resolution: metres per cell.
        ceiling_margin: metres above the camera beyond which points are outliers.

    Returns:
        ``indices`` ``(T, Hm * Wm)`` long (rank, -1 none) and ``masks_outliers`` ``(T, H, W)`` bool.
    """
    frames = points.shape[0]
    map_h, map_w = int(map_size[0]), int(map_size[1])
    rows, cols, inside = world_to_cells(points[None], world_shift[None], (map_h, map_w), resolution)
    height = points[..., 1]
    outliers = (depth == 0) | ~inside[0] | (height > camera_y.to(height)[:, None, None] + ceiling_margin)
    inlier = ~outliers.flatten(1)  # (T, H*W)
    rank = inlier.long().cumsum(dim=1) - 1
    cells = map_h * map_w
    dump = frames * cells  # one extra slot takes every outlier
    offsets = torch.arange(frames)[:, None] * cells
    target = torch.where(inlier, (rows[0] * map_w + cols[0]).flatten(1) + offsets, dump).flatten()
    heights = height.flatten()
    best = torch.full((dump + 1,), float("-inf"), dtype=heights.dtype)
    best = best.scatter_reduce(0, target, heights, reduce="amax", include_self=True)
    top = inlier.flatten() & (heights == best[target])
    winner = torch.full((dump + 1,), -1, dtype=torch.long)
    winner = winner.scatter_reduce(0, target, torch.where(top, rank.flatten(), -1), reduce="amax")
    return winner[:dump].view(frames, cells), outliers


def stored_intrinsics(intrinsics: torch.Tensor, height: int, width: int) -> torch.Tensor | None:
    """The ``intrinsics`` dataset a file needs: None when they are SMNet's preset (the readers' default)."""
    same = torch.equal(intrinsics.float(), smnet_intrinsics(height, width))
    return None if same else intrinsics.float()


def write_crop(
    root: str | Path,
    split: str,
    name: str,
    rgb: torch.Tensor,
    depth: torch.Tensor,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    floor_shift: Sequence[float],
    floor_semmap: torch.Tensor,
    resolution: float,
    map_size: Sequence[int],
    *,
    semantic: torch.Tensor | None = None,
    attrs: Mapping[str, object] | None = None,
    ceiling_margin: float = CEILING_MARGIN,
    points: bool = True,
) -> CropRecord:
    """Write one training crop as SMNet's ``build_crops`` leaves it: frames, placement, maxH file.

    Files: ``smnet_training_data/{name}.h5`` (the per-frame datasets, ``projection_indices`` world points of
    every pixel, ``masks_outliers`` = no depth, ``intrinsics`` unless SMNet's preset, ``semantic`` when
    given) and ``smnet_training_data_maxHIndices_{split}/{name}.h5`` (``indices``, ``masks_outliers``).

    Args:
        root: dataset folder.
        split: ``train`` or ``val`` (names the maxH folder).
        name: ``{env}_{k}``.
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` z-depth in metres (0 = none).
        pose: ``(T, 4, 4)`` OpenCV camera-to-world.
        intrinsics: ``(3, 3)`` pixels the projections use (and the files record).
        floor_shift: ``map_world_shift`` ``(x, y, z)`` metres of the floor map.
        floor_semmap: ``(H, W)`` floor ground truth (its size is the floor map's).
        resolution: metres per cell.
        map_size: ``(Hm, Wm)`` crop cells.
        semantic: ``(T, H, W)`` per-pixel labels to store (t4m's extension; the Seg-GT baselines read them).
        attrs: attributes of the crop file.
        ceiling_margin: metres above the camera beyond which points are outliers.
        points: store ``projection_indices`` (SMNet's files have them; no t4m loader reads them, and they
            are most of a crop file's size).

    Returns:
        The crop's :class:`CropRecord`.
    """
    height, width = depth.shape[-2:]
    keep = stored_intrinsics(intrinsics, height, width)
    back = as_stored(rgb, depth, pose)
    depth_m, pose_m = back["depth"], back["pose"]
    intrinsics = intrinsics.float()
    shift = torch.tensor([float(v) for v in floor_shift], dtype=torch.float32)
    on_floor = project_to_map(
        depth_m[None],
        intrinsics,
        pose_m[None],
        shift[None],
        tuple(floor_semmap.shape),
        resolution,
        ceiling_margin,
    )
    dim = place_crop(on_floor.observed[0], map_size)
    min_y, max_y, min_x, max_x = dim
    world = depth_to_world_points(depth_m[None], intrinsics, pose_m[None])[0]
    crop_shift = floor_crop_shift(floor_shift, min_y, min_x, resolution)
    indices, outliers = published_maxh(
        world, depth_m, pose_m[:, 1, 3], crop_shift, map_size, resolution, ceiling_margin
    )
    extra = {PROJECTION_INDICES.key: PROJECTION_INDICES.stored(world.numpy())} if points else {}
    extra[MASKS_OUTLIERS.key] = MASKS_OUTLIERS.stored((depth_m == 0).numpy())
    write_frames(
        crop_path(root, name), rgb, depth, pose, intrinsics=keep, semantic=semantic, extra=extra, attrs=attrs
    )
    write_h5(
        maxh_path(root, split, name),
        {
            MAXH_INDICES.key: MAXH_INDICES.stored(indices.numpy()),
            MAXH_OUTLIERS.key: MAXH_OUTLIERS.stored(outliers.numpy()),
        },
    )
    semmap = floor_semmap[min_y : max_y + 1, min_x : max_x + 1].numpy().astype(np.int32)
    observed = (indices >= 0).any(dim=0).view(*map_size).numpy()
    return CropRecord(name, dim, semmap, observed)
