"""Vectorised torch ray caster for box scenes: rgb, depth and per-pixel labels of posed cameras.

Rays follow the t4m camera convention (OpenCV, pixel centres at ``(u + 0.5, v + 0.5)``): for a pinhole the
ray of pixel ``(u, v)`` is ``R @ ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`` from the camera centre, so
the ray parameter of a hit is directly its z-depth along the optical axis; for an equirectangular panorama
(``camera="equirect"``, :mod:`t4m.geometry.equirect`) it is ``R`` times the pixel's unit ray, so the ray
parameter is the range. Intersections use the slab method over all rays x all boxes, in chunks of rays
that bound memory.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.geometry import check_camera, equirect_rays
from t4m.world.materials import shade_texture
from t4m.world.scene import Scene

__all__ = ["Frames", "HitRecord", "camera_rays", "cast_frames", "intersect_boxes", "render"]

_S_AXIS = torch.tensor([[2, 1, 2], [0, 0, 2], [0, 1, 0]])
_T_AXIS = torch.tensor([[1, 2, 1], [2, 2, 0], [1, 0, 1]])
"""Surface coordinate axes ``[normal_axis, grain_axis]``: s runs along the grain, t across it (height on
vertical faces unless the grain is vertical)."""


class Frames(NamedTuple):
    """Rendered frames.

    Attributes:
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` float32 metres (z-depth, or the range along the ray for panoramas), 0 where
            nothing is hit, at most ``max_depth``.
        label: ``(T, H, W)`` int64 label of the hit box (0 = void, also where nothing is hit).
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    label: torch.Tensor


class HitRecord(NamedTuple):
    """Nearest hit of each ray.

    Attributes:
        t: ``(R,)`` ray parameter of the hit (``inf`` where none).
        box: ``(R,)`` long index of the hit box, -1 where none.
        axis: ``(R,)`` long axis (0 x, 1 y, 2 z) of the face that was hit.
    """

    t: torch.Tensor
    box: torch.Tensor
    axis: torch.Tensor


def camera_rays(
    pose: torch.Tensor, intrinsics: torch.Tensor, height: int, width: int, camera: str = "pinhole"
) -> tuple[torch.Tensor, torch.Tensor]:
    """World-frame rays of every pixel, scaled so that the ray parameter is the frame's depth.

    Args:
        pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices (metres).
        intrinsics: ``(3, 3)`` pinhole matrix in pixels (not read for ``camera="equirect"``).
        height: image height H in pixels.
        width: image width W in pixels.
        camera: ``"pinhole"`` or ``"equirect"`` (a 360-degree panorama).

    Returns:
        origins ``(T, H, W, 3)`` and directions ``(T, H, W, 3)`` in world metres (pinhole: directions have
        unit camera-frame z, the ray parameter is z-depth; equirect: unit directions, it is the range).
    """
    if pose.ndim != 3 or pose.shape[-2:] != (4, 4):
        raise ValueError(f"pose must have shape (T, 4, 4), got {tuple(pose.shape)}")
    if intrinsics.shape != (3, 3):
        raise ValueError(f"intrinsics must have shape (3, 3), got {tuple(intrinsics.shape)}")
    pose = pose.to(torch.float32)
    if check_camera(camera) == "equirect":
        cam = equirect_rays(height, width, device=pose.device)
    else:
        k = intrinsics.to(device=pose.device, dtype=torch.float32)
        v, u = torch.meshgrid(
            torch.arange(height, device=pose.device, dtype=torch.float32),
            torch.arange(width, device=pose.device, dtype=torch.float32),
            indexing="ij",
        )
        cam = torch.stack(
            [(u + 0.5 - k[0, 2]) / k[0, 0], (v + 0.5 - k[1, 2]) / k[1, 1], torch.ones_like(u)], dim=-1
        )
    directions = torch.einsum("tij,hwj->thwi", pose[:, :3, :3], cam)
    origins = pose[:, None, None, :3, 3].expand_as(directions)
    return origins, directions


def intersect_boxes(
    origins: torch.Tensor,
    directions: torch.Tensor,
    lo: torch.Tensor,
    hi: torch.Tensor,
    pairs_per_chunk: int = 1 << 21,
    eps: float = 1e-5,
) -> HitRecord:
    """Nearest ray-box hits by the slab method, over all rays x all boxes, chunked over rays.

    Boxes that contain a ray's origin are not hit by it (rays start outside every box in a scene).

    Args:
        origins: ``(R, 3)`` ray origins (metres).
        directions: ``(R, 3)`` ray directions (any non-zero length).
        lo: ``(N, 3)`` box minimum corners.
        hi: ``(N, 3)`` box maximum corners.
        pairs_per_chunk: ray-box pairs processed at once (bounds memory to about 40 bytes per pair).
        eps: minimum ray parameter of a hit.

    Returns:
        :class:`HitRecord` of ``(R,)`` tensors.
    """
    if origins.shape != directions.shape or origins.ndim != 2 or origins.shape[-1] != 3:
        raise ValueError(
            f"origins and directions must both have shape (R, 3), got {tuple(origins.shape)} and "
            f"{tuple(directions.shape)}"
        )
    if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[-1] != 3:
        raise ValueError(
            f"lo and hi must both have shape (N, 3), got {tuple(lo.shape)} and {tuple(hi.shape)}"
        )
    count = origins.shape[0]
    lo, hi = lo.to(origins), hi.to(origins)
    t_out = torch.full((count,), float("inf"), device=origins.device, dtype=origins.dtype)
    box_out = torch.full((count,), -1, device=origins.device, dtype=torch.long)
    if lo.shape[0] == 0 or count == 0:
        return HitRecord(t=t_out, box=box_out, axis=torch.zeros_like(box_out))
    safe = torch.where(directions.abs() < 1e-12, torch.full_like(directions, 1e-12), directions)
    inv = 1.0 / safe
    chunk = max(1, pairs_per_chunk // lo.shape[0])
    for start in range(0, count, chunk):
        o = origins[start : start + chunk, None, :]
        i = inv[start : start + chunk, None, :]
        t1, t2 = (lo - o) * i, (hi - o) * i
        t_near = torch.minimum(t1, t2).amax(dim=-1)  # (C, N)
        t_far = torch.maximum(t1, t2).amin(dim=-1)
        hit = (t_near <= t_far) & (t_near > eps)
        best, box = torch.where(hit, t_near, float("inf")).min(dim=-1)
        t_out[start : start + chunk] = best
        box_out[start : start + chunk] = torch.where(torch.isfinite(best), box, -1)
    # The face hit is the slab entered last, found again for the winning box only.
    b = box_out.clamp_min(0)
    near = torch.minimum((lo[b] - origins) * inv, (hi[b] - origins) * inv)
    return HitRecord(t=t_out, box=box_out, axis=near.argmax(dim=-1))


def _tile_boxes(
    lo: torch.Tensor, hi: torch.Tensor, pose: torch.Tensor, intrinsics: torch.Tensor, tiles: torch.Tensor
) -> torch.Tensor:
    """Which boxes can be seen through which image tiles of one camera (conservative culling).

    Args:
        lo: ``(N, 3)`` box minimum corners (world metres).
        hi: ``(N, 3)`` box maximum corners.
        pose: ``(4, 4)`` OpenCV camera-to-world matrix.
        intrinsics: ``(3, 3)`` pixels.
        tiles: ``(P, 4)`` tile pixel ranges ``(u0, v0, u1, v1)`` (end exclusive).

    Returns:
        ``(P, N)`` bool: the box's projection may overlap the tile. Boxes entirely behind the camera never
        do; boxes crossing the camera plane always may.
    """
    select = torch.tensor(
        [[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=torch.bool, device=lo.device
    )
    corners = torch.where(select[None], hi[:, None, :], lo[:, None, :])  # (N, 8, 3)
    cam = (corners - pose[:3, 3]) @ pose[:3, :3]  # camera-frame corners
    z = cam[..., 2]
    near = 1e-3
    ahead, behind = (z > near).all(dim=-1), (z <= near).all(dim=-1)
    zc = z.clamp_min(near)
    u = intrinsics[0, 0] * cam[..., 0] / zc + intrinsics[0, 2]
    v = intrinsics[1, 1] * cam[..., 1] / zc + intrinsics[1, 2]
    u0, u1, v0, v1 = u.amin(-1), u.amax(-1), v.amin(-1), v.amax(-1)  # (N,)
    t = tiles.to(device=lo.device, dtype=lo.dtype)[:, :, None]
    first, last = t + 0.5 - 1e-3, t - 0.5 + 1e-3  # outermost pixel centres of each tile, with rounding slack
    overlap = (u1 >= first[:, 0]) & (u0 <= last[:, 2]) & (v1 >= first[:, 1]) & (v0 <= last[:, 3])
    return (overlap & ahead) | (~ahead & ~behind)


def _tiles(height: int, width: int, tile: int) -> torch.Tensor:
    """``(P, 4)`` long tile ranges ``(u0, v0, u1, v1)`` covering an image, row-major."""
    return torch.tensor(
        [
            (u, v, min(u + tile, width), min(v + tile, height))
            for v in range(0, height, tile)
            for u in range(0, width, tile)
        ]
    )


def cast_frames(
    scene_lo: torch.Tensor,
    scene_hi: torch.Tensor,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    height: int,
    width: int,
    tile: int = 32,
    pairs_per_chunk: int = 1 << 21,
    camera: str = "pinhole",
) -> tuple[torch.Tensor, torch.Tensor, HitRecord]:
    """Cast every pixel ray of T cameras, tile by tile, each tile against the boxes it can see.

    Args:
        scene_lo: ``(N, 3)`` box minimum corners (world metres).
        scene_hi: ``(N, 3)`` box maximum corners.
        pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices.
        intrinsics: ``(3, 3)`` pixels.
        height: image height H.
        width: image width W.
        tile: tile side in pixels.
        pairs_per_chunk: ray-box pairs per chunk of :func:`intersect_boxes`.
        camera: ``"pinhole"`` or ``"equirect"``; a panorama's tiles are cast against every box (the
            culling projects box corners through the pinhole).

    Returns:
        origins ``(T*H*W, 3)``, directions ``(T*H*W, 3)`` (row-major over t, v, u), and the
        :class:`HitRecord` of every ray, its box indices into the scene's boxes.
    """
    origins, directions = camera_rays(pose, intrinsics, height, width, camera)
    frames = origins.shape[0]
    k = intrinsics.to(device=pose.device, dtype=torch.float32)
    tiles = _tiles(height, width, tile)
    t_all = torch.full((frames, height, width), float("inf"), device=pose.device)
    box_all = torch.full((frames, height, width), -1, dtype=torch.long, device=pose.device)
    axis_all = torch.zeros((frames, height, width), dtype=torch.long, device=pose.device)
    for f in range(frames):
        if camera == "equirect":
            visible = torch.ones(tiles.shape[0], scene_lo.shape[0], dtype=torch.bool, device=pose.device)
        else:
            visible = _tile_boxes(scene_lo, scene_hi, pose[f].to(torch.float32), k, tiles)
        for index, (u0, v0, u1, v1) in enumerate(tiles.tolist()):
            boxes = visible[index].nonzero()[:, 0]
            if boxes.numel() == 0:
                continue
            o = origins[f, v0:v1, u0:u1].reshape(-1, 3)
            d = directions[f, v0:v1, u0:u1].reshape(-1, 3)
            hit = intersect_boxes(o, d, scene_lo[boxes], scene_hi[boxes], pairs_per_chunk)
            shape = (v1 - v0, u1 - u0)
            t_all[f, v0:v1, u0:u1] = hit.t.reshape(shape)
            box_all[f, v0:v1, u0:u1] = torch.where(hit.box >= 0, boxes[hit.box.clamp_min(0)], -1).reshape(
                shape
            )
            axis_all[f, v0:v1, u0:u1] = hit.axis.reshape(shape)
    record = HitRecord(t=t_all.reshape(-1), box=box_all.reshape(-1), axis=axis_all.reshape(-1))
    return origins.reshape(-1, 3), directions.reshape(-1, 3), record


def render(
    scene: Scene,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    height: int,
    width: int,
    generator: torch.Generator | None = None,
    max_depth: float = HABITAT_MAX_DEPTH,
    noise_std: float = 0.012,
    tile: int = 32,
    pairs_per_chunk: int = 1 << 21,
    camera: str = "pinhole",
) -> Frames:
    """Render rgb, depth and labels of a scene seen by posed cameras.

    Shading: textured albedo x (ambient + (1 - ambient) * lambert(n . light)) x light tint, a soft contact
    darkening near the floor, then Gaussian pixel noise of ``noise_std`` (drawn from ``generator``).

    Args:
        scene: the boxes to render.
        pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices (metres).
        intrinsics: ``(3, 3)`` pinhole matrix in pixels.
        height: image height H in pixels.
        width: image width W in pixels.
        generator: randomness of the pixel noise (None: no noise).
        max_depth: depth clamp in metres (Habitat's 10 m).
        noise_std: standard deviation of the rgb noise in [0, 1] units.
        tile: side in pixels of the image tiles whose rays are cast together against the boxes they can see.
        pairs_per_chunk: ray-box pairs per chunk of :func:`intersect_boxes`.
        camera: ``"pinhole"`` (depth is z-depth) or ``"equirect"`` (360-degree panoramas; depth is the
            range along each pixel's ray; ``intrinsics`` not read).

    Returns:
        :class:`Frames` with rgb ``(T, H, W, 3)`` uint8, depth ``(T, H, W)`` float32 metres and label
        ``(T, H, W)`` int64.
    """
    device = pose.device
    lo = scene.lo.to(device)
    origins, directions, hits = cast_frames(
        lo, scene.hi.to(device), pose, intrinsics, height, width, tile, pairs_per_chunk, camera
    )
    frames = pose.shape[0]
    found = hits.box >= 0
    box = hits.box.clamp_min(0)
    depth = torch.where(found, hits.t.clamp(max=max_depth), torch.zeros_like(hits.t))
    label = torch.where(found, scene.label.to(device)[box], torch.zeros_like(box))

    rgb = torch.zeros(origins.shape[0], 3, device=device)
    index = found.nonzero()[:, 0]
    b, axis = box[index], hits.axis[index]
    point = origins[index] + hits.t[index, None] * directions[index]
    local = point - lo[b]
    grain = scene.grain.to(device)[b]
    s = torch.gather(local, 1, _S_AXIS.to(device)[axis, grain][:, None])[:, 0]
    t = torch.gather(local, 1, _T_AXIS.to(device)[axis, grain][:, None])[:, 0]
    albedo = shade_texture(
        scene.kind.to(device)[b],
        s,
        t,
        scene.colour_a.to(device)[b],
        scene.colour_b.to(device)[b],
        scene.scale.to(device)[b],
        scene.seed.to(device)[b],
    )
    normal = torch.zeros_like(point)
    sign = -torch.sign(torch.gather(directions[index], 1, axis[:, None]))
    normal.scatter_(1, axis[:, None], sign)
    lambert = (normal @ torch.tensor(scene.light_dir, device=device)).clamp_min(0.0)
    shade = scene.ambient + (1.0 - scene.ambient) * lambert
    contact = torch.where(axis == 1, torch.ones_like(shade), 0.8 + 0.2 * (point[:, 1] / 0.25).clamp(0.0, 1.0))
    rgb[index] = albedo * (shade * contact)[:, None] * torch.tensor(scene.tint, device=device)
    if generator is not None and noise_std > 0:
        rgb = rgb + noise_std * torch.randn(rgb.shape, generator=generator).to(device)
    rgb = (rgb.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
    shape = (frames, height, width)
    return Frames(rgb=rgb.reshape(*shape, 3), depth=depth.reshape(shape), label=label.reshape(shape))
