"""Pose refinement: per-frame se(3) corrections that make each frame's soft projection agree with a map.

Frame t's pose becomes ``pose_t @ exp(xi_t)`` (kornia's ``Se3.exp``; ``xi = [v, omega]``, translation in
metres and rotation vector in radians, both in the camera frame, so the rotation turns about the camera
centre). The corrections minimise, by gradient descent (``torch.optim.Adam``), the mean squared difference
between the frame's soft projection (:func:`~t4m.geometry.soft_projection.soft_splat`) and the target map
over the cells both observe, summed over coarse-to-fine average poolings of both maps (the coarse levels
see a misalignment of several cells, the finest one resolves it below a cell). A top-down map of labels is
blind to a vertical shift, so by default the maps also carry each cell's height (world y / height_scale),
which the frame's projection computes from its corrected pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from kornia.geometry.liegroup import Se3

from t4m.geometry.checks import check_dim_match, check_map_size, check_positive, check_shape
from t4m.geometry.projection import depth_to_camera_points
from t4m.geometry.soft_projection import (
    SoftRule,
    SoftSplat,
    cells_to_dense,
    soft_splat,
    splat_features,
)

__all__ = ["PoseRefinement", "reference_map", "refine_poses"]

HEIGHT_SCALE: float = 0.3
"""Metres of height that weigh in the refinement's loss as much as a feature difference of 1."""

REFINE_RULE = SoftRule(tau=1.0)
"""The refinement's default soft projection: a temperature of 1 m makes each cell nearly the mean of the
pixels reaching it, a smoother function of the pose than the sharp z-buffer mapping uses (which leaves
more local minima on scenes of large flat surfaces)."""

REFINE_SCALES: tuple[int, ...] = (16, 8, 4, 2, 1)
"""Average-pooling sizes (cells) of the refinement loss's levels, coarse to fine."""


class PoseRefinement(NamedTuple):
    """Result of :func:`refine_poses`.

    Attributes:
        pose: ``(T, 4, 4)`` refined camera-to-world matrices (metres), detached.
        correction: ``(T, 6)`` the se(3) corrections ``[v (m), omega (rad)]``, ``pose = initial @ exp(xi)``;
            zero for frames not refined.
        losses: the loss before each optimiser step.
    """

    pose: torch.Tensor
    correction: torch.Tensor
    losses: list[float]


class _Options(NamedTuple):
    map_size: tuple[int, int]
    rule: SoftRule
    height_scale: float | None


def _project(
    features: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    options: _Options,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Dense soft projection of N frames: maps ``(N, C', Hm, Wm)`` (features, then height / height_scale)
    and masses ``(N, Hm, Wm)`` (0 where a frame does not observe the cell)."""
    frames = depth.shape[0]
    splat: SoftSplat = soft_splat(
        depth,
        intrinsics,
        pose,
        world_shift.expand(frames, 3),
        options.map_size,
        options.rule,
        grid=tuple(features.shape[-2:]),
    )
    table = features.to(splat.points.dtype)
    if options.height_scale is not None:
        heights = splat.points[..., 1][:, None] / options.height_scale  # (N, 1, h, w)
        table = torch.cat([table, heights], dim=1)
    maps = cells_to_dense(splat_features(table, splat), splat.rows, frames, options.map_size)
    return maps, splat.mass * splat.observed


def _fuse(maps: torch.Tensor, mass: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mass-weighted mean ``(C', Hm, Wm)`` of N frames' maps; its mask ``(Hm, Wm)``: some frame sees it."""
    total = mass.sum(dim=0)
    fused = (maps * mass[:, None]).sum(dim=0) / total.clamp_min(1e-12)
    return fused, total > 0


def reference_map(
    features: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    rule: SoftRule = REFINE_RULE,
    height_scale: float | None = HEIGHT_SCALE,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The map T frames agree on: their soft projections fused by weight mass, for :func:`refine_poses`.

    Args:
        features: ``(T, C, h, w)`` per-pixel features (e.g. one-hot labels or a model's features), on the
            grid of pixels that is projected (``h, w`` = the image's size for every pixel).
        depth: ``(T, H, W)`` z-depth in metres (0 = no depth).
        intrinsics: ``(3, 3)`` or ``(T, 3, 3)`` pinhole matrices in pixels.
        pose: ``(T, 4, 4)`` camera-to-world matrices (metres).
        world_shift: ``(3,)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        rule: the soft projection's options (:class:`~t4m.geometry.soft_projection.SoftRule`).
        height_scale: metres; appends the channel ``height / height_scale``; None leaves it out.

    Returns:
        The map ``(C + 1, Hm, Wm)`` (``C`` without heights) and its observed mask ``(Hm, Wm)`` bool.
    """
    options = _options(map_size, rule, height_scale)
    _check_frames(features, depth, pose, world_shift)
    return _fuse(*_project(features, depth, intrinsics, pose, world_shift[None], options))


def _options(*values: object) -> _Options:
    options = _Options(*values)
    height_scale = options.height_scale
    return options._replace(
        map_size=check_map_size(options.map_size),
        height_scale=None if height_scale is None else check_positive(height_scale, "height_scale"),
    )


def _check_frames(
    features: torch.Tensor, depth: torch.Tensor, pose: torch.Tensor, world_shift: torch.Tensor
) -> None:
    sizes = check_shape(features, ("T", "C", "h", "w"), "features", hint="per-pixel features of each frame")
    check_shape(depth, ("T", "H", "W"), "depth", hint="z-depth in metres, one map per frame")
    check_shape(pose, ("T", 4, 4), "pose", hint="one camera-to-world 4x4 matrix per frame")
    check_shape(world_shift, (3,), "world_shift", hint="world [x, y, z] of map cell (0, 0), metres")
    for name, tensor in (("depth", depth), ("pose", pose)):
        check_dim_match("T", name, tensor.shape[0], "features", sizes["T"])


def _pooled_loss(
    maps: torch.Tensor,
    mass: torch.Tensor,
    target: torch.Tensor,
    target_mass: torch.Tensor,
    scales: Sequence[int],
) -> torch.Tensor:
    """Sum over ``scales`` of the weighted mean squared difference of the average-pooled maps
    ``(N, C', Hm, Wm)`` and ``target`` ``(C', Hm, Wm)``, each cell weighing the product of the frame's and
    the target's weight masses (``(N, Hm, Wm)``, ``(Hm, Wm)``): continuous in the pose, unlike a mask."""
    weight = (mass * target_mass)[:, None]  # (N, 1, Hm, Wm)
    loss = maps.new_zeros(())
    for scale in scales:
        pooled_weight = F.avg_pool2d(weight, scale, ceil_mode=True)
        safe = pooled_weight.clamp_min(1e-12)
        pooled = F.avg_pool2d(maps * weight, scale, ceil_mode=True) / safe
        wanted = F.avg_pool2d(target[None] * weight, scale, ceil_mode=True) / safe
        squared = ((pooled - wanted) ** 2).sum(dim=1, keepdim=True)
        loss = loss + (squared * pooled_weight).sum() / pooled_weight.sum().clamp_min(1e-12)
    return loss


def refine_poses(
    features: torch.Tensor,
    depth: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    target: tuple[torch.Tensor, torch.Tensor] | None = None,
    frames: Sequence[int] | None = None,
    rule: SoftRule = REFINE_RULE,
    height_scale: float | None = HEIGHT_SCALE,
    scales: Sequence[int] = REFINE_SCALES,
    steps: int = 150,
    lr: float = 0.01,
) -> PoseRefinement:
    """Correct the poses of some frames of a sequence so that their soft projections agree with a map.

    Args:
        features: ``(T, C, h, w)`` per-pixel features (one-hot labels, or a model's features or class
            probabilities), on the grid of pixels that is projected.
        depth: ``(T, H, W)`` z-depth in metres (0 = no depth).
        intrinsics: ``(3, 3)`` or ``(T, 3, 3)`` pinhole matrices in pixels.
        pose: ``(T, 4, 4)`` initial camera-to-world matrices (metres).
        world_shift: ``(3,)`` metres, world ``[x, y, z]`` of map cell (0, 0).
        map_size: ``(Hm, Wm)`` cells.
        target: the map ``(C', Hm, Wm)`` and its observed mask ``(Hm, Wm)`` bool to agree with
            (:func:`reference_map` of other frames, or a model's map; ``C' = C + 1`` with heights), or None
            for :func:`reference_map` of the frames not refined, at their initial poses.
        frames: indices of the frames to correct; default every frame with a target, else all but frame 0.
        rule: the soft projection's options (:class:`~t4m.geometry.soft_projection.SoftRule`).
        height_scale: metres per unit of the height channel, None for none (see :func:`reference_map`).
        scales: average-pooling sizes (cells) of the loss's levels.
        steps: Adam steps, the learning rate annealed to 0 over them (cosine).
        lr: Adam's learning rate (metres and radians per step at most, roughly).

    Returns:
        :class:`PoseRefinement`.
    """
    options = _options(map_size, rule, height_scale)
    _check_frames(features, depth, pose, world_shift)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive int (optimiser steps), got {steps!r}")
    lr = check_positive(lr, "lr")
    count = features.shape[0]
    if frames is None:
        chosen = list(range(count)) if target is not None else list(range(1, count))
    else:
        chosen = [int(t) for t in frames]
    if not chosen or any(not 0 <= t < count for t in chosen) or len(set(chosen)) != len(chosen):
        raise ValueError(
            f"frames must be distinct indices in [0, {count}) of the frames to refine, got {chosen}"
        )
    if target is None:
        others = [t for t in range(count) if t not in chosen]
        if not others:
            raise ValueError("without a target map, at least one frame must stay fixed as the reference")
        with torch.no_grad():
            reference = _intrinsics_of(intrinsics, others)
            target = _fuse(
                *_project(
                    features[others], depth[others], reference, pose[others], world_shift[None], options
                )
            )
    target_map, target_mask = target
    dtype = torch.promote_types(depth.dtype, torch.float32)
    initial = pose[chosen].detach().to(dtype)
    pivot = _pivots(depth[chosen], _intrinsics_of(intrinsics, chosen)).to(dtype)
    initial, back = initial @ pivot, torch.linalg.inv(pivot)
    xi = torch.zeros(len(chosen), 6, device=pose.device, dtype=dtype, requires_grad=True)
    optimiser = torch.optim.Adam([xi], lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps)
    chosen_intrinsics = _intrinsics_of(intrinsics, chosen)
    losses = []
    for _ in range(steps):
        optimiser.zero_grad()
        corrected = initial @ Se3.exp(xi).matrix() @ back
        maps, mass = _project(
            features[chosen], depth[chosen], chosen_intrinsics, corrected, world_shift[None], options
        )
        loss = _pooled_loss(maps, mass, target_map.to(maps.dtype), target_mask.to(maps.dtype), scales)
        losses.append(float(loss.detach()))
        loss.backward()
        optimiser.step()
        schedule.step()
    with torch.no_grad():  # kornia's Se3 holds its translation as a Parameter
        refined = pose.detach().to(dtype).clone()
        refined[chosen] = initial @ Se3.exp(xi).matrix() @ back
        correction = torch.zeros(count, 6, device=pose.device, dtype=dtype)
        relative = torch.linalg.inv(pose[chosen].detach().to(dtype)) @ refined[chosen]
        correction[chosen] = Se3.from_matrix(relative).log()
    return PoseRefinement(pose=refined, correction=correction, losses=losses)


def _pivots(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """``(N, 4, 4)`` translations to the centroid of each frame's points (camera frame, metres): the
    corrections turn about it, which keeps their rotation and translation from trading off."""
    points = depth_to_camera_points(depth[:, None], intrinsics)[:, 0]  # (N, H, W, 3)
    valid = (depth > 0)[..., None].to(points.dtype)
    centre = (points * valid).sum(dim=(1, 2)) / valid.sum(dim=(1, 2)).clamp_min(1)
    pivot = torch.eye(4, device=depth.device, dtype=points.dtype).repeat(depth.shape[0], 1, 1)
    pivot[:, :3, 3] = centre
    return pivot


def _intrinsics_of(intrinsics: torch.Tensor, frames: list[int]) -> torch.Tensor:
    """``intrinsics`` of the listed frames: the shared ``(3, 3)`` matrix, or rows of ``(T, 3, 3)``."""
    return intrinsics if intrinsics.ndim == 2 else intrinsics[frames]
