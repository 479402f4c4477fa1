"""Pinhole intrinsics from a field of view, with SMNet's preset (docs/conventions.md, "Intrinsics")."""

from __future__ import annotations

import math

import torch

__all__ = ["SMNET_VFOV", "intrinsics_from_fov", "smnet_intrinsics"]

SMNET_VFOV: float = math.radians(67.5)
"""Vertical field of view of SMNet's 480x640 Habitat renders, radians."""


def intrinsics_from_fov(
    height: int,
    width: int,
    vfov: float,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Pinhole matrix of a ``height x width`` image with vertical field of view ``vfov``.

    Follows SMNet: ``hfov = (W / H) * vfov`` (not the pinhole-consistent value),
    ``fx = W / (2 tan(hfov / 2))``, ``fy = H / (2 tan(vfov / 2))``, ``cx = W / 2``, ``cy = H / 2``.

    Args:
        height: image height ``H`` in pixels.
        width: image width ``W`` in pixels.
        vfov: vertical field of view in radians, in (0, pi); the derived hfov must also be below pi.
        device: device of the result.
        dtype: dtype of the result (default: torch's default float dtype).

    Returns:
        ``(3, 3)`` matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    """
    for value, name in ((height, "height"), (width, "width")):
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"{name} must be a positive int (pixels), got {value!r}")
    hfov = width / height * vfov
    if not (0 < vfov < math.pi and hfov < math.pi):
        raise ValueError(
            f"vfov must be in (0, pi) radians with hfov = (W/H) * vfov < pi, got vfov={vfov!r}, hfov={hfov!r}"
            " (did you pass degrees? use math.radians)"
        )
    fx = width / (2.0 * math.tan(hfov / 2.0))
    fy = height / (2.0 * math.tan(vfov / 2.0))
    return torch.tensor(
        [[fx, 0.0, width / 2.0], [0.0, fy, height / 2.0], [0.0, 0.0, 1.0]], device=device, dtype=dtype
    )


def smnet_intrinsics(
    height: int = 480,
    width: int = 640,
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """SMNet's preset (vfov 67.5 deg), ``(3, 3)`` pixels.

    At 480x640: fx = 320, fy ~ 359.2, cx = 320, cy = 240.
    """
    return intrinsics_from_fov(height, width, SMNET_VFOV, device=device, dtype=dtype)
