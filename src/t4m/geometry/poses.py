"""Habitat sensor states <-> camera-to-world poses of an OpenCV camera (docs/conventions.md, "Frames").

Habitat describes each sensor by a position ``p`` (metres, y-up world) and a rotation quaternion ordered
``(x, y, z, w)`` of an OpenGL-style camera (x right, y up, looking down -z). t4m's poses are 4x4
camera-to-world matrices of an OpenCV camera (x right, y down, z forward):

    camera_to_world = [[R(q), p], [0, 1]] @ diag(1, -1, -1, 1)

so an identity Habitat rotation gives an OpenCV camera looking along world -Z, its image "down" along -Y.
kornia's quaternions are ``(w, x, y, z)``; the reordering happens here and nowhere else.
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion

from t4m.geometry.checks import check_shape

__all__ = ["camera_to_world_to_habitat", "habitat_to_camera_to_world"]


def _gl_to_cv(like: torch.Tensor) -> torch.Tensor:
    """``diag(1, -1, -1, 1)`` (4, 4) on the device and dtype of ``like``; it is its own inverse."""
    return torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], device=like.device, dtype=like.dtype))


def habitat_to_camera_to_world(positions: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """Camera-to-world poses of OpenCV cameras from Habitat sensor states.

    Args:
        positions: ``(..., 3)`` sensor positions in metres (world, y-up).
        rotations: ``(..., 4)`` sensor rotations as quaternions ``(x, y, z, w)`` (need not be unit; they are
            normalised). Same leading shape as ``positions``.

    Returns:
        ``(..., 4, 4)`` camera-to-world matrices (metres), ``[[R(q), p], [0, 1]] @ diag(1, -1, -1, 1)``, in
        the floating dtype of ``rotations``. Differentiable w.r.t. both inputs.
    """
    check_shape(positions, ("...", 3), "positions", hint="Habitat sensor positions (..., 3) in metres")
    check_shape(rotations, ("...", 4), "rotations", hint="Habitat quaternions (..., 4) ordered x, y, z, w")
    if positions.shape[:-1] != rotations.shape[:-1]:
        raise ValueError(
            f"positions (..., 3) and rotations (..., 4) need the same leading shape, got "
            f"{tuple(positions.shape)} and {tuple(rotations.shape)}"
        )
    if not rotations.is_floating_point():
        rotations = rotations.to(torch.get_default_dtype())
    positions = positions.to(rotations.dtype)
    # Habitat (x, y, z, w) -> kornia (w, x, y, z).
    rotation = quaternion_to_rotation_matrix(torch.roll(rotations, shifts=1, dims=-1))  # (..., 3, 3)
    top = torch.cat([rotation, positions[..., :, None]], dim=-1)  # (..., 3, 4)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    gl_to_world = torch.cat([top, bottom], dim=-2)  # (..., 4, 4)
    return gl_to_world @ _gl_to_cv(gl_to_world)


def camera_to_world_to_habitat(pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Habitat sensor states of OpenCV camera-to-world poses (inverse of :func:`habitat_to_camera_to_world`).

    Args:
        pose: ``(..., 4, 4)`` rigid camera-to-world matrices (metres), floating point.

    Returns:
        positions ``(..., 3)`` metres and rotations ``(..., 4)`` unit quaternions ``(x, y, z, w)`` with
        ``w >= 0`` (of the quaternions ``q`` and ``-q`` of a rotation, the one with non-negative real part).
    """
    check_shape(pose, ("...", 4, 4), "pose", hint="camera-to-world matrices (..., 4, 4)")
    if not pose.is_floating_point():
        raise TypeError(f"pose must be a floating-point tensor, got dtype {pose.dtype}")
    gl_to_world = pose @ _gl_to_cv(pose)
    quaternion = rotation_matrix_to_quaternion(gl_to_world[..., :3, :3].contiguous())  # (..., 4) w, x, y, z
    quaternion = torch.where(quaternion[..., :1] < 0, -quaternion, quaternion)
    return gl_to_world[..., :3, 3], torch.roll(quaternion, shifts=-1, dims=-1)
