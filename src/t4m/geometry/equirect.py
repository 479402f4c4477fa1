"""The equirectangular (360-degree panorama) camera model, in t4m's OpenCV camera frame.

A panorama of ``H x W`` pixels covers every direction around the camera centre. In the camera frame
(x right, y down, z forward; docs/conventions.md) the pixel coordinate ``(x, y)`` (pixel ``(u, v)`` has its
centre at ``(u + 0.5, v + 0.5)``, as for the pinhole) has

    longitude  lon = 2 pi x / W - pi     (0 straight ahead along +z, increasing to the right, [-pi, pi))
    latitude   lat = pi / 2 - pi y / H   (+pi/2 straight up at the top edge, -pi/2 down at the bottom)

and the unit ray ``(cos lat sin lon, -sin lat, cos lat cos lon)``: the centre column looks along +z,
``lon = -pi/2`` along -x (left), ``lon = +pi/2`` along +x (right), the left and right edges behind (-z).

A depth image of a panorama means one of two things (``depth_kind``):

- ``"range"``: the distance along the pixel's ray, metres (what t4m's panoramas store: defined for every
  direction). The point is ``range * ray``.
- ``"z"``: z-depth along the optical axis, as the pinhole frames store. It fixes a point only on rays that
  point forward (``ray_z > 0``); rays with ``ray_z <= Z_RAY_MIN`` (perpendicular to z or behind the camera,
  where a z-depth >= 0 cannot describe the point) give the camera centre, as depth 0 does (no depth).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, get_args

import torch

from t4m.geometry.checks import check_depth, check_map_size, check_shape

__all__ = [
    "CAMERA_MODELS",
    "DEPTH_KINDS",
    "Z_RAY_MIN",
    "CameraModel",
    "DepthKind",
    "camera_points_to_equirect",
    "check_camera",
    "equirect_angles",
    "equirect_directions",
    "equirect_rays",
    "equirect_to_camera_points",
]

CameraModel = Literal["pinhole", "equirect"]
DepthKind = Literal["range", "z"]
CAMERA_MODELS: tuple[str, ...] = get_args(CameraModel)
"""Camera models the projectors unproject: ``pinhole`` (intrinsics, z-depth) and ``equirect`` (panoramas,
range depth; intrinsics ignored)."""
DEPTH_KINDS: tuple[str, ...] = get_args(DepthKind)
Z_RAY_MIN: float = 1e-6
"""Smallest forward component ``ray_z`` of a unit ray whose z-depth is turned into a point."""


def check_camera(camera: str) -> str:
    """Check that ``camera`` names a camera model of :data:`CAMERA_MODELS`; return it."""
    if camera not in CAMERA_MODELS:
        raise ValueError(
            f"camera must be one of {list(CAMERA_MODELS)} (pinhole: intrinsics and z-depth; equirect: "
            f"360-degree panoramas with range depth), got {camera!r}"
        )
    return camera


def _check_depth_kind(depth_kind: str) -> str:
    if depth_kind not in DEPTH_KINDS:
        raise ValueError(
            f"depth_kind must be 'range' (distance along the ray) or 'z' (z-depth), got {depth_kind!r}"
        )
    return depth_kind


def _angles(pixels: torch.Tensor, image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Longitude and latitude ``(...)`` radians of pixel coordinates ``(..., 2)`` ``(x, y)`` of an
    ``(H, W)`` panorama."""
    height, width = image_size
    longitude = pixels[..., 0] * (2 * math.pi / width) - math.pi
    latitude = math.pi / 2 - pixels[..., 1] * (math.pi / height)
    return longitude, latitude


def equirect_angles(
    height: int, width: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Longitude and latitude of every pixel centre of an ``H x W`` panorama.

    Returns:
        longitude ``(H, W)`` radians (``2 pi (u + 0.5) / W - pi``, the same in every row) and latitude
        ``(H, W)`` radians (``pi / 2 - pi (v + 0.5) / H``, the same in every column).
    """
    height, width = check_map_size((height, width))
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return _angles(torch.stack([u, v], dim=-1) + 0.5, (height, width))


def equirect_directions(longitude: torch.Tensor, latitude: torch.Tensor) -> torch.Tensor:
    """Unit camera-frame rays ``(..., 3)`` ``(cos lat sin lon, -sin lat, cos lat cos lon)`` of longitude and
    latitude ``(...)`` radians (broadcast together)."""
    cos_lat = torch.cos(latitude)
    return torch.stack(
        torch.broadcast_tensors(
            cos_lat * torch.sin(longitude), -torch.sin(latitude), cos_lat * torch.cos(longitude)
        ),
        dim=-1,
    )


def equirect_rays(
    height: int, width: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """``(H, W, 3)`` unit camera-frame ray of every pixel centre of an ``H x W`` panorama."""
    return equirect_directions(*equirect_angles(height, width, device, dtype))


def _equirect_unproject(
    depth: torch.Tensor,
    image_size: tuple[int, int],
    pixels: torch.Tensor | None = None,
    depth_kind: str = "range",
) -> torch.Tensor:
    """Unchecked :func:`equirect_to_camera_points` of depth ``(..., h, w)`` sampled at ``pixels``
    ``(h, w, 2)`` (pixel coordinates of the ``image_size`` panorama; default every pixel centre) ->
    ``(..., h, w, 3)``."""
    if pixels is None:
        rays = equirect_rays(*image_size, device=depth.device, dtype=depth.dtype)
    else:
        rays = equirect_directions(*_angles(pixels.to(device=depth.device, dtype=depth.dtype), image_size))
    with torch.autocast(depth.device.type, enabled=False):
        if depth_kind == "z":
            forward = rays[..., 2]
            scale = torch.where(forward > Z_RAY_MIN, 1 / forward.clamp_min(Z_RAY_MIN), 0)
            return (depth * scale)[..., None] * rays
        return depth[..., None] * rays


def equirect_to_camera_points(depth: torch.Tensor, depth_kind: DepthKind = "range") -> torch.Tensor:
    """Unproject panorama depth to OpenCV camera-frame points (pixel centres at ``(u + 0.5, v + 0.5)``).

    Args:
        depth: ``(B, T, H, W)`` metres, finite, >= 0 (0 = no depth, gives the camera centre); its meaning is
            ``depth_kind``'s.
        depth_kind: ``"range"``: distance along each pixel's ray (the norm of the point); ``"z"``: z-depth
            (the point's z); rays with forward component ``<= Z_RAY_MIN`` then give the camera centre.

    Returns:
        ``(B, T, H, W, 3)`` points ``(x, y, z)`` in metres, camera frame, in float32 (float64 for float64
        depth), differentiable w.r.t. depth.
    """
    check_shape(depth, ("B", "T", "H", "W"), "depth", hint="panorama depth in metres, one map per frame")
    check_depth(depth)
    depth_kind = _check_depth_kind(depth_kind)
    depth = depth.to(torch.promote_types(depth.dtype, torch.float32))
    return _equirect_unproject(depth, (depth.shape[-2], depth.shape[-1]), depth_kind=depth_kind)


def camera_points_to_equirect(
    points: torch.Tensor, image_size: Sequence[int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points into an ``(H, W)`` panorama: the inverse of the unprojection.

    Args:
        points: ``(..., 3)`` camera-frame points in metres.
        image_size: ``(H, W)`` pixels.

    Returns:
        pixel coordinates ``(..., 2)`` ``(x, y)`` (pixel ``(u, v)`` covers ``[u, u + 1) x [v, v + 1)``;
        ``x`` in ``[0, W)``, wrapping around behind the camera) and range ``(...)`` metres (the points'
        norm). The camera centre itself gets longitude and latitude 0.
    """
    check_shape(points, ("...", 3), "points", hint="camera-frame points in metres")
    height, width = check_map_size(image_size)
    x, y, z = points.unbind(-1)
    longitude = torch.atan2(x, z)
    latitude = torch.atan2(-y, torch.hypot(x, z))
    column = torch.remainder((longitude + math.pi) * (width / (2 * math.pi)), width)
    row = (math.pi / 2 - latitude) * (height / math.pi)
    return torch.stack([column, row], dim=-1), torch.linalg.vector_norm(points, dim=-1)
