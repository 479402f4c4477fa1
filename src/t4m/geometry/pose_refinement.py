"""Pose refinement: per-frame se(3) corrections that make each frame's soft projection agree with a map.

Frame t's pose becomes ``pose_t @ exp(xi_t)`` (kornia's ``Se3.exp``; ``xi = [v, omega]``, translation in
metres and rotation vector in radians, both in the camera frame, so the rotation turns about the camera
centre). The corrections minimise, by gradient descent (``torch.optim.Adam``), the mean squared difference
between the frame's soft projection (:func:`~t4m.geometry.soft_projection.soft_splat`) and the target map
over the cells both observe, summed over coarse-to-fine average poolings of both maps (the coarse levels
see a misalignment of several cells, the finest one resolves it below a cell). A top-down map of labels is
blind to a vertical shift, so by default the maps also carry each cell's height (world y / height_scale),
which the frame's projection computes from its corrected pose.

A per-cell mean height or label mix depends on where a frame sees the cell from, so a single frame never
matches the others' fused map exactly: the map term's optimum sits a few centimetres off the truth on
scenes of large flat surfaces. Where the reference frames' depth is at hand, a second, view-independent
term removes that bias: the point-to-plane distance of the frame's points to the surfaces the reference
frames see (each point looked up in a reference image by projecting it there, as dense ICP does), under a
robust Geman-McClure penalty so that occluded points and wrong look-ups weigh little.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from kornia.filters import spatial_gradient
from kornia.geometry.liegroup import Se3
from kornia.geometry.linalg import transform_points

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

PLANE_SCALE: float = 0.02
"""Metres: the point-to-plane distance at which the Geman-McClure penalty reaches half its ceiling, at
the end of the refinement."""

PLANE_SCALE_START: float = 0.1
"""Metres: the penalty's scale at the start, wide enough that a frame 10 cm / 5 degrees off still feels
the surfaces it should lie on."""

PLANE_GATE: float = 0.3
"""Metres: a point farther than this from the reference point it is looked up at is no match."""

PLANE_POINTS: int = 4096
"""Points per refined frame in the point-to-plane term (every k-th pixel with depth)."""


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


class _Surfaces(NamedTuple):
    """The reference frames' surfaces for the point-to-plane term (camera frames, metres)."""

    world_to_camera: torch.Tensor  # (R, 4, 4)
    intrinsics: torch.Tensor  # (R, 3, 3)
    points: torch.Tensor  # (R, H * W, 3)
    normals: torch.Tensor  # (R, H * W, 3) unit, 0 at depth edges and holes
    size: tuple[int, int]  # (H, W)


def _surfaces(depth: torch.Tensor, intrinsics: torch.Tensor, pose: torch.Tensor) -> _Surfaces:
    """Points and normals of R reference frames (depth ``(R, H, W)``); a pixel's normal is the cross
    product of its point's image gradients, zeroed where a 3 x 3 neighbourhood has a hole or its depth spans
    more than a tenth of the pixel's (an occlusion edge, where the gradient spans two surfaces)."""
    frames, height, width = depth.shape
    points = depth_to_camera_points(depth[:, None], intrinsics)[:, 0]  # (R, H, W, 3)
    gradient = spatial_gradient(points.permute(0, 3, 1, 2), mode="diff")  # (R, 3, 2, H, W)
    normals = torch.linalg.cross(gradient[:, :, 0], gradient[:, :, 1], dim=1)
    normals = F.normalize(normals, dim=1).permute(0, 2, 3, 1)
    near = -F.max_pool2d(-depth[:, None], 3, 1, 1)[:, 0]  # 0 next to a hole
    far = F.max_pool2d(depth[:, None], 3, 1, 1)[:, 0]
    smooth = (near > 0) & (far - near < 0.1 * depth)
    intrinsics = intrinsics.expand(frames, 3, 3)
    return _Surfaces(
        world_to_camera=torch.linalg.inv(pose),
        intrinsics=intrinsics,
        points=points.reshape(frames, -1, 3),
        normals=(normals * smooth[..., None]).reshape(frames, -1, 3),
        size=(height, width),
    )


def _samples(depth: torch.Tensor, intrinsics: torch.Tensor, count: int) -> torch.Tensor:
    """``(N, n, 3)`` camera-frame points of at most ``count`` valid pixels per frame (depth ``(N, H, W)``),
    every k-th in raster order; a frame with fewer repeats its last (a repeat weighs like any point)."""
    points = depth_to_camera_points(depth[:, None], intrinsics)[:, 0].flatten(1, 2)  # (N, H * W, 3)
    rows = []
    for frame_points, valid in zip(points, depth.flatten(1) > 0, strict=True):
        index = valid.nonzero()[:, 0]
        if index.numel() == 0:
            raise ValueError("a frame to refine has no valid depth; give it depth or leave it out of frames")
        stride = -(-index.numel() // count)
        index = index[::stride]
        rows.append(frame_points[F.pad(index, (0, count - index.numel()), value=int(index[-1]))])
    return torch.stack(rows)


def _plane_loss(points: torch.Tensor, surfaces: _Surfaces, scale: float, gate: float) -> torch.Tensor:
    """Mean Geman-McClure penalty ``r^2 / (r^2 + scale^2)`` of the point-to-plane distances ``r`` (metres)
    of world points ``(N, n, 3)`` to the reference surfaces, each point matched in every reference image it
    projects into to the pixel it lands on (no gradient through the match, as in ICP); matches farther than
    ``gate`` metres, or at a pixel without a normal, are dropped."""
    refs = surfaces.world_to_camera.shape[0]
    flat_points = points.reshape(1, -1, 3).expand(refs, -1, -1)  # (R, N * n, 3)
    camera = transform_points(surfaces.world_to_camera, flat_points)  # each point in each reference camera
    pixels = torch.einsum("rij,rkj->rki", surfaces.intrinsics, camera)
    depth = pixels[..., 2]
    front = depth > 1e-3
    uv = (pixels[..., :2] / torch.where(front, depth, 1)[..., None]).detach().floor()
    height, width = surfaces.size
    inside = front & (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
    lookup = torch.where(inside, uv[..., 1] * width + uv[..., 0], 0).long()[..., None].expand(-1, -1, 3)
    match = torch.gather(surfaces.points, 1, lookup)  # (R, N * n, 3)
    normal = torch.gather(surfaces.normals, 1, lookup)
    offset = camera - match
    keep = inside & (normal.abs().sum(dim=-1) > 0) & (offset.detach().norm(dim=-1) < gate)
    squared = ((offset * normal).sum(dim=-1)) ** 2
    penalty = squared / (squared + scale**2)
    return (penalty * keep).sum() / keep.sum().clamp_min(1)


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
    plane_weight: float = 10.0,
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
        plane_weight: weight of the point-to-plane term against the frames not refined (their depth at
            their given poses; none when every frame is refined), beside the map term's weight of 1. The
            map term alone stops a few centimetres off on scenes of large flat surfaces; 0 refines on the
            map term alone.

    Returns:
        :class:`PoseRefinement`.
    """
    options = _options(map_size, rule, height_scale)
    _check_frames(features, depth, pose, world_shift)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive int (optimiser steps), got {steps!r}")
    lr = check_positive(lr, "lr")
    if not plane_weight >= 0:
        raise ValueError(f"plane_weight must be >= 0 (0 = map term only), got {plane_weight!r}")
    count = features.shape[0]
    if frames is None:
        chosen = list(range(count)) if target is not None else list(range(1, count))
    else:
        chosen = [int(t) for t in frames]
    if not chosen or any(not 0 <= t < count for t in chosen) or len(set(chosen)) != len(chosen):
        raise ValueError(
            f"frames must be distinct indices in [0, {count}) of the frames to refine, got {chosen}"
        )
    others = [t for t in range(count) if t not in chosen]
    if target is None:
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
    surfaces = None
    if plane_weight > 0 and others:
        with torch.no_grad():
            surfaces = _surfaces(
                depth[others].to(dtype), _intrinsics_of(intrinsics, others).to(dtype), pose[others].to(dtype)
            )
            samples = _samples(depth[chosen].to(dtype), chosen_intrinsics.to(dtype), PLANE_POINTS)
    losses = []
    for step in range(steps):
        optimiser.zero_grad()
        corrected = initial @ Se3.exp(xi).matrix() @ back
        maps, mass = _project(
            features[chosen], depth[chosen], chosen_intrinsics, corrected, world_shift[None], options
        )
        loss = _pooled_loss(maps, mass, target_map.to(maps.dtype), target_mask.to(maps.dtype), scales)
        if surfaces is not None:
            world = transform_points(corrected, samples)
            loss = loss + plane_weight * _plane_loss(world, surfaces, _plane_scale(step, steps), PLANE_GATE)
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


def _plane_scale(step: int, steps: int) -> float:
    """The point-to-plane penalty's scale at ``step``: PLANE_SCALE_START shrinking geometrically to
    PLANE_SCALE over the first half of the steps, a wide basin first and a sharp optimum last."""
    progress = min(1.0, 2 * step / steps)
    return PLANE_SCALE_START * (PLANE_SCALE / PLANE_SCALE_START) ** progress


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
