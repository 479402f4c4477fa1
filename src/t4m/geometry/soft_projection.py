"""Differentiable projection: egocentric features splatted into map cells under a soft z-buffer.

Each pixel's world point ``(X, Y, Z)`` (:mod:`t4m.geometry.projection`) has the continuous cell coordinate
``(x, z) = ((X - shift_x) / res, (Z - shift_z) / res)``; cell centres sit at integer coordinates (the cell
rule ``round``). With ``weights="bilinear"`` the pixel reaches the 4 cells around ``(x, z)`` with the
bilinear weights ``b(p, c)``; with ``weights="nearest"`` only the cell ``(round(z), round(x))``, ``b = 1``.
Among one frame's pixels reaching cell ``c`` a soft z-buffer favours the highest:

    w(p, c) = b(p, c) * softmax_{q in c}(Y_q / tau)_p        (per cell, after subtracting its max height)
    mass(c) = sum_p w(p, c)                 feature(c) = sum_p w(p, c) f_p / mass(c)

and the cell is observed in the frame where ``mass(c) > threshold``. Outliers as in
:func:`~t4m.geometry.projection.project_to_map` (depth 0, cell off the map, above the ceiling clip) reach
no cell. Everything is differentiable w.r.t. features, depth, pose and intrinsics (the cells a pixel reaches
are discrete; the weights are not). ``tau = 0`` is the hard z-buffer: the highest pixel of the cell, ties to
the highest pixel index, so ``tau = 0`` with nearest weights gives ``project_to_map``'s winners exactly
(``tau -> 0`` gives them too, except that exactly tied heights share the weight equally).

Pixels are the image pixels on the features' grid (``pixels="features"``: feature pixel ``(i, j)`` of an
``h x w`` map stands for image pixel ``(round(i (H - 1) / (h - 1)), round(j (W - 1) / (w - 1)))``, the
image pixel nearest to it under the ``align_corners=True`` rule the memory's reads use, with that pixel's
depth, ray and the feature ``features[..., i, j]``), or every image pixel (``pixels="image"``: features
upsampled bilinearly with ``align_corners=True``, as the published model does, at ``4 C H W`` bytes a
frame).

The result is sparse: the splat's entries ``(cell, pixel, weight)`` of the observed cells, and the cell
features of the observed cells only, ordered like the memory's reads
(:class:`t4m.models.memory.sampling.ObservedFeatures`: by frame, then batch item, then cell).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from t4m.constants import CEILING_MARGIN, MAP_RESOLUTION
from t4m.geometry.checks import (
    check_dim_match,
    check_intrinsics,
    check_map_size,
    check_number,
    check_positive,
    check_shape,
    check_tensor,
    checks_values,
)
from t4m.geometry.equirect import CameraModel, check_camera
from t4m.geometry.projection import (
    _camera_points,
    _check_frame_depth,
    _check_pose,
    _inliers,
    _pixel_centres,
    _transform,
    world_to_cells,
)

__all__ = [
    "SOFT_RULE",
    "SOFT_TAU",
    "SOFT_THRESHOLD",
    "SequenceSplat",
    "SoftMapProjection",
    "SoftProjector",
    "SoftRule",
    "SoftSplat",
    "cells_to_dense",
    "soft_cells",
    "soft_project_to_map",
    "soft_splat",
    "soft_splat_sequences",
    "splat_features",
]

Weights = Literal["bilinear", "nearest"]
Pixels = Literal["features", "image"]

SOFT_TAU: float = 0.01
"""Default soft z-buffer temperature, metres: pixels 1 cm below a cell's highest weigh ``1/e`` as much."""

SOFT_THRESHOLD: float = 0.05
"""Default weight mass above which a cell counts as observed in a frame. The mass lies in (0, 1]: it is the
softmax-weighted mean of the bilinear weights, about 1/4 for a cell evenly covered by points of one
height, so a threshold well below that keeps every covered cell."""


class SoftSplat(NamedTuple):
    """Geometry of the soft projection of N frames (a flat batch): who reaches which observed cell, how much.

    Needs no features, so it can be computed before the frames are encoded.

    Attributes:
        rows: ``(K,)`` long, ascending, the observed cells as rows ``n * Hm * Wm + cell`` of the N frames.
        offsets: ``(K,)`` long, start of each row's entries in ``pixels`` / ``weights``.
        pixels: ``(E,)`` long, row ``n * P + p`` of each entry's pixel (``P = h * w`` pixels of the grid).
        weights: ``(E,)`` normalised weights ``w(p, c) / mass(c)``: each row's entries sum to 1.
        mass: ``(N, Hm, Wm)`` weight mass per cell, 0 where no pixel reaches it; differentiable.
        observed: ``(N, Hm, Wm)`` bool, ``mass > threshold``.
        points: ``(N, h, w, 3)`` world points in metres of the grid's pixels; differentiable.
        grid: ``(h, w)``, the pixel grid the entries index.
    """

    rows: torch.Tensor
    offsets: torch.Tensor
    pixels: torch.Tensor
    weights: torch.Tensor
    mass: torch.Tensor
    observed: torch.Tensor
    points: torch.Tensor
    grid: tuple[int, int]


class SoftMapProjection(NamedTuple):
    """Result of :func:`soft_project_to_map`, in the layout of the memory's reads
    (:class:`t4m.models.memory.sampling.ObservedFeatures`).

    Attributes:
        values: ``(K, C)`` normalised cell feature of each observed (frame, batch item, cell) entry, sorted by
            frame t, then batch item b, then cell.
        cells: ``(K,)`` long, row ``b * Hm * Wm + cell`` of each entry in a flattened (B * Hm * Wm) map.
        counts: T ints, entries of each frame (they sum to K).
        mass: ``(B, T, Hm, Wm)`` weight mass per frame and cell.
        observed: ``(B, Hm, Wm)`` bool, some frame observes the cell.
    """

    values: torch.Tensor
    cells: torch.Tensor
    counts: list[int]
    mass: torch.Tensor
    observed: torch.Tensor


@dataclass(frozen=True)
class SoftRule:
    """How the soft projection splats pixels into cells (every option checked when the rule is made).

    Attributes:
        resolution: metres per cell, > 0.
        ceiling_margin: metres; points with ``Y > camera_Y + ceiling_margin`` are outliers.
        tau: soft z-buffer temperature in metres, >= 0 (0: hard z-buffer).
        weights: ``"bilinear"`` (4 cells) or ``"nearest"`` (the cell of the cell rule).
        threshold: weight mass in [0, 1) above which a cell is observed.
        pixels: ``"features"`` (the pixels on the features' grid) or ``"image"`` (every image pixel).
        camera: the frames' camera model, ``"pinhole"`` (z-depth, intrinsics) or ``"equirect"`` (360-degree
            panoramas, range depth; intrinsics not read), as :func:`~t4m.geometry.project_to_map`'s.
    """

    resolution: float = MAP_RESOLUTION
    ceiling_margin: float = CEILING_MARGIN
    tau: float = SOFT_TAU
    weights: Weights = "bilinear"
    threshold: float = SOFT_THRESHOLD
    pixels: Pixels = "features"
    camera: CameraModel = "pinhole"

    def __post_init__(self) -> None:
        check_positive(self.resolution, "resolution")
        check_number(self.ceiling_margin, "ceiling_margin")
        tau = check_number(self.tau, "tau")
        if not tau >= 0 or tau == float("inf"):
            raise ValueError(
                f"tau must be a finite temperature >= 0 in metres (0: hard z-buffer), got {tau!r}"
            )
        if self.weights not in ("bilinear", "nearest"):
            raise ValueError(f"weights must be 'bilinear' or 'nearest', got {self.weights!r}")
        if self.pixels not in ("features", "image"):
            raise ValueError(
                f"pixels must be 'features' (the features' grid) or 'image', got {self.pixels!r}"
            )
        threshold = check_number(self.threshold, "threshold")
        if not 0 <= threshold < 1:
            raise ValueError(f"threshold must be in [0, 1) (a weight mass), got {threshold!r}")
        check_camera(self.camera)

    def grid(self, feature_size: Sequence[int]) -> tuple[int, int] | None:
        """The pixel grid splatted for features of ``feature_size`` ``(h, w)``: it, or None (every pixel)."""
        return (int(feature_size[0]), int(feature_size[1])) if self.pixels == "features" else None


SOFT_RULE = SoftRule()
"""The default :class:`SoftRule`: 5 cm cells, 0.5 m ceiling margin, :data:`SOFT_TAU`, bilinear weights,
:data:`SOFT_THRESHOLD`, the features' grid."""


def _grid_pixels(grid: tuple[int, int], image: tuple[int, int], device: torch.device) -> torch.Tensor:
    """``(h, w)`` long flat image pixel ``v * W + u`` nearest to each point of an ``h x w`` grid under the
    ``align_corners=True`` rule: ``v = round(i (H - 1) / (h - 1))``, ``u = round(j (W - 1) / (w - 1))``."""
    (h, w), (height, width) = grid, image
    v = torch.round(torch.arange(h, device=device) * ((height - 1) / max(h - 1, 1))).long()
    u = torch.round(torch.arange(w, device=device) * ((width - 1) / max(w - 1, 1))).long()
    return v[:, None] * width + u[None, :]


def _splat_entries(
    points: torch.Tensor,
    inlier: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: tuple[int, int],
    resolution: float,
    weights: str,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every (pixel, neighbouring cell) pair of N frames' P points.

    Returns keys ``(N, P, k)`` long ``n * Hm * Wm + cell`` (``N * Hm * Wm`` where the pair is dropped),
    bilinear weights ``(N, P, k)``, heights ``(N, P, k)`` metres and keep ``(N, P, k)`` bool; ``k = 4``
    (bilinear) or 1 (nearest).
    """
    height, width = map_size
    frames = points.shape[0]
    shift = world_shift.to(device=points.device, dtype=points.dtype)[:, None]  # (N, 1, 3)
    x = (points[..., 0] - shift[..., 0]) / resolution
    z = (points[..., 2] - shift[..., 2]) / resolution
    limit = float(max(height, width) + 1)
    if weights == "nearest":
        cols = torch.round(x.detach()).clamp(-limit, limit).long()[..., None]
        rows = torch.round(z.detach()).clamp(-limit, limit).long()[..., None]
        bilinear = torch.ones_like(x)[..., None]
    else:
        x0 = torch.floor(x.detach()).clamp(-limit, limit)
        z0 = torch.floor(z.detach()).clamp(-limit, limit)
        fx, fz = x - x0, z - z0
        cols = (x0.long()[..., None] + torch.tensor([0, 1, 0, 1], device=x.device)).clamp(-1, width)
        rows = (z0.long()[..., None] + torch.tensor([0, 0, 1, 1], device=x.device)).clamp(-1, height)
        bilinear = torch.stack(((1 - fz) * (1 - fx), (1 - fz) * fx, fz * (1 - fx), fz * fx), dim=-1)
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    keep = inlier[..., None] & inside & (bilinear.detach() > 0)
    offsets = torch.arange(frames, device=points.device)[:, None, None] * (height * width)
    keys = torch.where(keep, offsets + rows * width + cols, frames * height * width)
    heights = points[..., 1][..., None].expand_as(bilinear)
    return keys, bilinear, heights, keep


def _soft_weights(
    keys: torch.Tensor,
    bilinear: torch.Tensor,
    heights: torch.Tensor,
    keep: torch.Tensor,
    slots: int,
    tau: float,
    corners: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per entry ``b * exp((Y - max_c Y) / tau)`` (or the hard z-buffer's 0/1 for ``tau = 0``) and per cell
    the softmax denominator ``(slots + 1,)`` (the last slot collects dropped entries). Entries are ``(E,)``
    flat, ``corners`` consecutive ones per pixel."""
    hmax = torch.full((slots + 1,), float("-inf"), device=heights.device, dtype=heights.dtype)
    hmax = hmax.scatter_reduce(0, keys, heights.detach(), reduce="amax", include_self=False)
    if tau > 0:
        softmax = torch.exp((heights - hmax[keys]) / tau) * keep
    else:
        # the highest pixel index among the cell's highest pixels (project_to_map's tie rule)
        pixel = torch.div(torch.arange(keys.numel(), device=keys.device), corners, rounding_mode="floor")
        is_top = keep & (heights.detach() == hmax[keys])
        candidate = torch.where(is_top, pixel, -1)
        best = torch.full((slots + 1,), -1, device=keys.device, dtype=torch.long)
        best = best.scatter_reduce(0, keys, candidate, reduce="amax", include_self=False)
        softmax = (is_top & (pixel == best[keys])).to(heights.dtype)
    total = torch.zeros(slots + 1, device=heights.device, dtype=heights.dtype).index_add(0, keys, softmax)
    return bilinear * softmax, total


class _Weighted(NamedTuple):
    """The soft projection's weights of N frames before they are grouped by cell (``S = N * Hm * Wm``
    slots, the last of ``S + 1`` collecting the dropped pairs): pair keys ``(E,)`` long, unnormalised
    weights ``(E,)``, per-slot weight sums ``(S + 1,)``, masses ``(N, Hm, Wm)``, observed ``(S,)`` bool, the
    frames' world points ``(N, h, w, 3)``, pairs per pixel and the grid ``(h, w)``."""

    keys: torch.Tensor
    unnormalised: torch.Tensor
    reached: torch.Tensor
    mass: torch.Tensor
    observed: torch.Tensor
    points: torch.Tensor
    corners: int
    grid: tuple[int, int]


def _weigh(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule,
    grid: Sequence[int] | None,
) -> _Weighted:
    """Check the arguments of :func:`soft_splat` and find its weights (:class:`_Weighted`)."""
    sizes = _check_frame_depth(depth, ("N",))
    _check_pose(pose, sizes, "depth", ("N",))
    check_shape(world_shift, ("N", 3), "world_shift", hint="world position [x, y, z] of cell (0, 0), metres")
    check_dim_match("N", "world_shift", world_shift.shape[0], "depth", sizes["N"])
    intrinsics = check_intrinsics(intrinsics, sizes["N"])
    map_size = check_map_size(map_size)
    image = (sizes["H"], sizes["W"])
    grid = image if grid is None else check_map_size(grid)
    frames, slots = sizes["N"], sizes["N"] * map_size[0] * map_size[1]

    flat = _grid_pixels(grid, image, depth.device)  # (h, w) image pixel of each grid point
    centres = _pixel_centres(*image, depth).reshape(-1, 2)[flat]  # (h, w, 2)
    sampled = depth.reshape(frames, -1)[:, flat][:, None]  # (N, 1, h, w)
    points = _transform(_camera_points(sampled, intrinsics, rule.camera, centres, image), pose[:, None])
    _, _, inside = world_to_cells(points, world_shift, map_size, rule.resolution)
    inlier = _inliers(sampled, points, pose[:, None], inside, rule.ceiling_margin)
    keys, bilinear, heights, keep = _splat_entries(
        points.flatten(1, 3), inlier.flatten(1), world_shift, map_size, rule.resolution, rule.weights
    )
    corners = keys.shape[-1]
    keys, bilinear, heights, keep = (t.reshape(-1) for t in (keys, bilinear, heights, keep))
    unnormalised, total = _soft_weights(keys, bilinear, heights, keep, slots, rule.tau, corners)
    reached = torch.zeros(slots + 1, device=keys.device, dtype=unnormalised.dtype)
    reached = reached.index_add(0, keys, unnormalised)
    mass = torch.where(total > 0, reached / torch.where(total > 0, total, 1), 0)[:slots]
    observed = mass.detach() > rule.threshold
    mass = mass.reshape(frames, *map_size)
    return _Weighted(keys, unnormalised, reached, mass, observed, points[:, 0], corners, grid)


def soft_splat(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule = SOFT_RULE,
    grid: Sequence[int] | None = None,
) -> SoftSplat:
    """The soft projection's geometry for N frames (a flat batch, e.g. one step of B sequences).

    Args:
        depth: ``(N, H, W)`` metres, finite, >= 0 (0 = no depth): z-depth, or the range along the ray for
            ``rule.camera == "equirect"``.
        intrinsics: ``(3, 3)`` or ``(N, 3, 3)`` pinhole matrices in pixels of the ``H x W`` image.
        pose: ``(N, 4, 4)`` OpenCV camera-to-world matrices (metres).
        world_shift: ``(N, 3)`` metres, world ``[x, y, z]`` of each frame's map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        rule: resolution, ceiling margin, temperature, weights and threshold (:class:`SoftRule`; its
            ``pixels`` is ``grid``'s business here).
        grid: ``(h, w)`` pixel grid to sample (the features' size), or None for every image pixel.

    Returns:
        :class:`SoftSplat`; differentiable w.r.t. depth, intrinsics and pose through ``weights`` and ``mass``.
    """
    weighted = _weigh(depth, intrinsics, pose, world_shift, map_size, rule, grid)
    keys, observed, corners = weighted.keys, weighted.observed, weighted.corners
    slots, shape = observed.numel(), (depth.shape[0], *weighted.mass.shape[1:])
    # the observed cells' entries, grouped by cell (entries of one cell contiguous, cells ascending)
    entry = torch.nonzero(observed[keys.clamp_max(slots - 1)] & (keys < slots)).squeeze(1)
    order = torch.sort(keys[entry], stable=True)
    entry, entry_keys = entry[order.indices], order.values
    rows = torch.nonzero(observed).squeeze(1)
    offsets = torch.searchsorted(entry_keys, rows)
    normalised = weighted.unnormalised[entry] / weighted.reached[entry_keys]
    return SoftSplat(
        rows=rows,
        offsets=offsets,
        pixels=torch.div(entry, corners, rounding_mode="floor"),
        weights=normalised,
        mass=weighted.mass,
        observed=observed.reshape(shape),
        points=weighted.points,
        grid=weighted.grid,
    )


def soft_cells(
    features: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule = SOFT_RULE,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The soft projection's cell features on the whole map, for graphs of fixed sizes (the exported
    mapper): what :func:`splat_features` of :func:`soft_splat` gives the observed cells, summed over the
    (pixel, cell) pairs by ``index_add`` instead of grouped per cell by a sort.

    Args:
        features: ``(N, C, h, w)`` egocentric features; splatted on their grid for ``rule.pixels ==
            "features"``, else bilinearly upsampled (``align_corners=True``) to every image pixel.
        depth, intrinsics, pose, world_shift, map_size, rule: as :func:`soft_splat`.

    Returns:
        ``(N, Hm * Wm, C)`` cell features (0 where not observed) and ``(N, Hm * Wm)`` bool observed.
    """
    channels = _check_features(features, ("N", "C", "h", "w"), (depth.shape[0],))
    grid = rule.grid(features.shape[-2:])
    weighted = _weigh(depth, intrinsics, pose, world_shift, map_size, rule, grid)
    table = _grid_table(features, weighted.grid)  # (N * h * w, C)
    pixels = torch.div(
        torch.arange(weighted.keys.numel(), device=depth.device), weighted.corners, rounding_mode="floor"
    )
    values = weighted.unnormalised.to(table.dtype)[:, None] * table[pixels]  # (E, C)
    slots = weighted.observed.numel()
    sums = table.new_zeros(slots + 1, channels).index_add(0, weighted.keys, values)[:slots]
    reached = weighted.reached[:slots, None].to(table.dtype)
    observed = weighted.observed
    cells = torch.where(observed[:, None], sums / torch.where(observed[:, None], reached, 1), 0)
    frames = depth.shape[0]
    return cells.reshape(frames, -1, channels), observed.reshape(frames, -1)


def _check_features(features: torch.Tensor, shape: tuple[str, ...], frames: Sequence[int]) -> int:
    """Check floating, finite ``features`` of ``shape`` whose leading sizes are ``frames``; -> channels."""
    names = shape[: len(frames)]
    sizes = check_shape(features, shape, "features", hint="egocentric features of the frames")
    if not features.is_floating_point():
        raise TypeError(f"features must be a floating-point tensor, got dtype {features.dtype}")
    for name, size in zip(names, frames, strict=True):
        check_dim_match(name, "features", sizes[name], "the splat", size)
    if checks_values(features) and not bool(torch.isfinite(features).all()):
        raise ValueError("features must be finite, got NaN or infinite entries")
    return sizes["C"]


def _grid_table(features: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """``(N * h * w, C)`` rows of the ``(N, C, h', w')`` features on the ``(h, w)`` grid, bilinearly
    upsampled to it (``align_corners=True``) where their size differs."""
    if tuple(features.shape[-2:]) != grid:
        features = F.interpolate(features, size=grid, mode="bilinear", align_corners=True)
    return features.permute(0, 2, 3, 1).reshape(-1, features.shape[1])


def _bag(
    features: torch.Tensor,
    pixels: torch.Tensor,
    offsets: torch.Tensor,
    weights: torch.Tensor,
    grid: tuple[int, int],
) -> torch.Tensor:
    """``(K, C)`` weighted sums of the rows ``pixels`` of the ``(N, C, h', w')`` features on the ``grid``
    (bilinearly upsampled to it, ``align_corners=True``, where their size differs), one bag per offset."""
    table = _grid_table(features, grid)
    # one bag per observed cell: autograd keeps the (E,) indices and weights, not (E, C) gathered rows
    return F.embedding_bag(pixels, table, offsets, mode="sum", per_sample_weights=weights.to(table.dtype))


def splat_features(features: torch.Tensor, splat: SoftSplat) -> torch.Tensor:
    """The normalised cell features of a :class:`SoftSplat`'s observed cells.

    Args:
        features: ``(N, C, h', w')`` egocentric features of the splat's N frames; bilinearly upsampled
            (``align_corners=True``) to the splat's grid where their size differs.

    Returns:
        ``(K, C)`` feature of each of ``splat.rows``, ``sum_p w(p, c) f_p / mass(c)``; differentiable w.r.t.
        features and the splat's weights.
    """
    _check_features(features, ("N", "C", "h", "w"), (splat.mass.shape[0],))
    return _bag(features, splat.pixels, splat.offsets, splat.weights, splat.grid)


class SequenceSplat(NamedTuple):
    """The soft projection's geometry of B sequences of T frames, laid out as the memory reads it (entries
    sorted by frame t, then batch item b, then cell, like
    :class:`t4m.models.memory.sampling.ObservedEntries`).

    Attributes:
        cells: ``(K,)`` long, row ``b * Hm * Wm + cell`` of each observed entry in a (B * Hm * Wm) map.
        counts: T ints, entries of each frame (they sum to K).
        offsets: ``(K,)`` long, start of each entry's pixels in ``pixels`` / ``weights``.
        pixels: ``(E,)`` long, row ``(b * T + t) * h * w + p`` of each pixel of the (B * T) frames' grids.
        weights: ``(E,)`` normalised weights (each entry's sum to 1); differentiable.
        mass: ``(B, T, Hm, Wm)`` weight mass per frame and cell; differentiable.
        observed: ``(B, Hm, Wm)`` bool, some frame observes the cell.
        grid: ``(h, w)`` pixel grid the entries index.
        batch_frames: ``(B, T)``.
    """

    cells: torch.Tensor
    counts: list[int]
    offsets: torch.Tensor
    pixels: torch.Tensor
    weights: torch.Tensor
    mass: torch.Tensor
    observed: torch.Tensor
    grid: tuple[int, int]
    batch_frames: tuple[int, int]

    def read(self, features: torch.Tensor) -> torch.Tensor:
        """``(K, C)`` normalised cell feature of every entry, from features ``(B, T, C, h', w')``
        (bilinearly upsampled to the grid, ``align_corners=True``, where their size differs)."""
        _check_features(features, ("B", "T", "C", "h", "w"), self.batch_frames)
        return _bag(features.flatten(0, 1), self.pixels, self.offsets, self.weights, self.grid)


def soft_splat_sequences(
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule = SOFT_RULE,
    feature_size: Sequence[int] | None = None,
) -> SequenceSplat:
    """:func:`soft_splat` of every frame of B sequences, one time step at a time, in the memory's layout.

    Args:
        depth: ``(B, T, H, W)`` z-depth in metres (0 = no depth; range for ``rule.camera == "equirect"``).
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pinhole matrices in pixels.
        pose: ``(B, T, 4, 4)`` OpenCV camera-to-world matrices (metres).
        world_shift: ``(B, 3)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        rule: the splat's options (:class:`SoftRule`).
        feature_size: ``(h, w)`` of the features to be read; needed for ``rule.pixels == "features"``.

    Returns:
        :class:`SequenceSplat`.
    """
    sizes = check_shape(depth, ("B", "T", "H", "W"), "depth", hint="z-depth in metres, one map per frame")
    check_shape(pose, ("B", "T", 4, 4), "pose", hint="one camera-to-world 4x4 matrix per frame")
    check_shape(world_shift, ("B", 3), "world_shift", hint="world position [x, y, z] of cell (0, 0), metres")
    for name, tensor in (("pose", pose), ("world_shift", world_shift)):
        check_dim_match("B", name, tensor.shape[0], "depth", sizes["B"])
    check_dim_match("T", "pose", pose.shape[1], "depth", sizes["T"])
    if rule.pixels == "features" and feature_size is None:
        raise ValueError("feature_size (h, w) is needed to splat the pixels on the features' grid")
    batch, steps = sizes["B"], sizes["T"]
    intrinsics = check_intrinsics(intrinsics, batch)
    map_size = check_map_size(map_size)
    grid = None if feature_size is None else rule.grid(feature_size)
    # one time step (B frames) at a time: the splat's working memory is one step's, whatever T is
    splats = [
        soft_splat(depth[:, t], intrinsics, pose[:, t], world_shift, map_size, rule, grid)
        for t in range(steps)
    ]
    grid = splats[0].grid
    grid_pixels = grid[0] * grid[1]
    pixels, offsets, start = [], [], 0
    for t, splat in enumerate(splats):  # entry rows b * P + p of step t -> (b * T + t) * P + p
        b = torch.div(splat.pixels, grid_pixels, rounding_mode="floor")
        pixels.append((b * steps + t) * grid_pixels + splat.pixels % grid_pixels)
        offsets.append(splat.offsets + start)
        start += splat.pixels.numel()
    return SequenceSplat(
        cells=torch.cat([splat.rows for splat in splats]),
        counts=[splat.rows.numel() for splat in splats],
        offsets=torch.cat(offsets),
        pixels=torch.cat(pixels),
        weights=torch.cat([splat.weights for splat in splats]),
        mass=torch.stack([splat.mass for splat in splats], dim=1),
        observed=torch.stack([splat.observed for splat in splats]).any(dim=0),
        grid=grid,
        batch_frames=(batch, steps),
    )


def soft_project_to_map(
    features: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule = SOFT_RULE,
) -> SoftMapProjection:
    """Soft projection of every frame of B sequences: :func:`soft_splat_sequences`, then its cell features.

    Args:
        features: ``(B, T, C, h, w)`` egocentric features.
        depth: ``(B, T, H, W)`` z-depth in metres (0 = no depth; range for ``rule.camera == "equirect"``).
        intrinsics: ``(3, 3)`` or ``(B, 3, 3)`` pinhole matrices in pixels.
        pose: ``(B, T, 4, 4)`` OpenCV camera-to-world matrices (metres).
        world_shift: ``(B, 3)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        rule: the splat's options (:class:`SoftRule`).

    Returns:
        :class:`SoftMapProjection` (values ``(K, C)``, cells ``(K,)``, counts, mass ``(B, T, Hm, Wm)``,
        observed ``(B, Hm, Wm)``).
    """
    sizes = check_shape(features, ("B", "T", "C", "h", "w"), "features", hint="egocentric features")
    for name, tensor in (("depth", depth), ("pose", pose)):
        check_dim_match("B", name, tensor.shape[0], "features", sizes["B"])
        check_dim_match("T", name, tensor.shape[1], "features", sizes["T"])
    splat = soft_splat_sequences(
        depth, intrinsics, pose, world_shift, map_size, rule, (sizes["h"], sizes["w"])
    )
    return SoftMapProjection(splat.read(features), splat.cells, splat.counts, splat.mass, splat.observed)


class SoftProjector(nn.Module):
    """The soft projection with its configuration held as module attributes (no parameters).

    ``forward`` is :func:`soft_project_to_map` over (B, T); :meth:`splat_sequences` finds the geometry alone
    (what a memory reads, :class:`SequenceSplat`), :meth:`splat` that of one flat batch of frames.

    Args:
        map_size: ``(Hm, Wm)`` cells.
        resolution, ceiling_margin, tau, weights, threshold, pixels, camera: the :class:`SoftRule`.
    """

    def __init__(
        self,
        map_size: Sequence[int],
        resolution: float = MAP_RESOLUTION,
        ceiling_margin: float = CEILING_MARGIN,
        tau: float = SOFT_TAU,
        weights: Weights = "bilinear",
        threshold: float = SOFT_THRESHOLD,
        pixels: Pixels = "features",
        camera: CameraModel = "pinhole",
    ) -> None:
        super().__init__()
        self.map_size = check_map_size(map_size)
        self.rule = SoftRule(resolution, ceiling_margin, tau, weights, threshold, pixels, camera)

    @property
    def resolution(self) -> float:
        """Metres per cell."""
        return self.rule.resolution

    @property
    def ceiling_margin(self) -> float:
        """Metres above the camera beyond which points are ceiling outliers."""
        return self.rule.ceiling_margin

    @property
    def camera(self) -> str:
        """The frames' camera model (``"pinhole"`` or ``"equirect"``)."""
        return self.rule.camera

    def splat(
        self,
        depth: torch.Tensor,
        intrinsics: torch.Tensor,
        pose: torch.Tensor,
        world_shift: torch.Tensor,
        feature_size: Sequence[int],
    ) -> SoftSplat:
        """:func:`soft_splat` of N frames: depth ``(N, H, W)`` metres, intrinsics ``(3, 3)|(N, 3, 3)``, pose
        ``(N, 4, 4)``, world_shift ``(N, 3)`` metres; ``feature_size`` ``(h, w)`` of their features."""
        grid = self.rule.grid(feature_size)
        return soft_splat(depth, intrinsics, pose, world_shift, self.map_size, self.rule, grid)

    def splat_sequences(
        self,
        depth: torch.Tensor,
        intrinsics: torch.Tensor,
        pose: torch.Tensor,
        world_shift: torch.Tensor,
        feature_size: Sequence[int],
        map_size: Sequence[int] | None = None,
    ) -> SequenceSplat:
        """:func:`soft_splat_sequences` of depth ``(B, T, H, W)`` metres, intrinsics ``(3, 3)|(B, 3, 3)``,
        pose ``(B, T, 4, 4)``, world_shift ``(B, 3)`` metres, for features of ``feature_size`` ``(h, w)``,
        onto this projector's map or ``map_size`` ``(Hm, Wm)`` (e.g. a whole floor)."""
        size = self.map_size if map_size is None else map_size
        return soft_splat_sequences(depth, intrinsics, pose, world_shift, size, self.rule, feature_size)

    def forward(
        self,
        features: torch.Tensor,
        depth: torch.Tensor,
        intrinsics: torch.Tensor,
        pose: torch.Tensor,
        world_shift: torch.Tensor,
    ) -> SoftMapProjection:
        """As :func:`soft_project_to_map`: features ``(B, T, C, h, w)``, depth ``(B, T, H, W)`` metres,
        intrinsics ``(3, 3)|(B, 3, 3)``, pose ``(B, T, 4, 4)``, world_shift ``(B, 3)`` metres."""
        return soft_project_to_map(features, depth, intrinsics, pose, world_shift, self.map_size, self.rule)

    def extra_repr(self) -> str:
        r = self.rule
        return (
            f"map_size={self.map_size}, resolution={r.resolution}, ceiling_margin={r.ceiling_margin}, "
            f"tau={r.tau}, weights={r.weights!r}, threshold={r.threshold}, pixels={r.pixels!r}, "
            f"camera={r.camera!r}"
        )


def cells_to_dense(
    values: torch.Tensor, rows: torch.Tensor, frames: int, map_size: Sequence[int]
) -> torch.Tensor:
    """``(N, C, Hm, Wm)`` map of sparse cell features ``values`` ``(K, C)`` at ``rows`` ``(K,)``
    (``n * Hm * Wm + cell``), zeros elsewhere; differentiable w.r.t. ``values``."""
    check_tensor(values, "values")
    height, width = check_map_size(map_size)
    dense = values.new_zeros(frames * height * width, values.shape[1]).index_copy(0, rows, values)
    return dense.reshape(frames, height, width, -1).permute(0, 3, 1, 2)
