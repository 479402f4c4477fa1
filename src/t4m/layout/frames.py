"""The per-frame datasets of a crop or tour file, both ways: what is stored and what the loaders read.

Stored (SMNet's layout, :data:`t4m.layout.schema.FRAME_FIELDS`): ``rgb`` (T, H, W, 3) uint8, ``depth``
(T, H, W) float32 z-depth divided by Habitat's 10 m, ``sensor_positions`` (T, 3) float32 metres and
``sensor_rotations`` (T, 4) float32 quaternions ``(x, y, z, w)`` of Habitat's OpenGL-style camera; optional
``intrinsics`` (3, 3) pixels (default SMNet's preset for H x W). Read (:class:`t4m.layout.batch.Frames`):
rgb (T, 3, H, W), depth in metres, OpenCV camera-to-world poses.
"""

from __future__ import annotations

import h5py
import numpy as np
import torch

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.geometry import camera_to_world_to_habitat, habitat_to_camera_to_world, smnet_intrinsics
from t4m.layout.batch import Frames
from t4m.layout.schema import DEPTH, INTRINSICS, RGB, SEMANTIC, SENSOR_POSITIONS, SENSOR_ROTATIONS

__all__ = [
    "QUATERNION_TOLERANCE",
    "as_stored",
    "decode_frames",
    "encode_frames",
    "file_intrinsics",
    "read_frames",
]

QUATERNION_TOLERANCE = 1e-3
"""Largest accepted | |q| - 1 | of a stored rotation (float32 files are good to about 1e-7)."""


def encode_frames(depth: torch.Tensor, pose: torch.Tensor) -> dict[str, np.ndarray]:
    """Depth and poses as SMNet's files store them (the inverse of :func:`decode_frames`).

    Args:
        depth: ``(T, H, W)`` z-depth in metres (0 = none).
        pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices (metres).

    Returns:
        ``depth`` ``(T, H, W)`` float32 divided by Habitat's 10 m (clamped to [0, 1]),
        ``sensor_positions`` ``(T, 3)`` float32 metres and ``sensor_rotations`` ``(T, 4)`` float32
        quaternions ``(x, y, z, w)`` of Habitat's OpenGL-style camera.
    """
    positions, rotations = camera_to_world_to_habitat(pose.detach().cpu().to(torch.float64))
    depth = (depth.detach().cpu().clamp(0.0, HABITAT_MAX_DEPTH) / HABITAT_MAX_DEPTH).numpy()
    return {
        DEPTH.key: DEPTH.stored(depth),
        SENSOR_POSITIONS.key: SENSOR_POSITIONS.stored(positions.numpy()),
        SENSOR_ROTATIONS.key: SENSOR_ROTATIONS.stored(rotations.numpy()),
    }


def decode_frames(
    rgb: np.ndarray | None, depth: np.ndarray, positions: np.ndarray, rotations: np.ndarray
) -> Frames:
    """The loaders' view of stored per-frame arrays.

    Args:
        rgb: ``(T, H, W, 3)`` uint8, or None to leave ``rgb`` out.
        depth: ``(T, H, W)`` stored depth in [0, 1].
        positions: ``(T, 3)`` Habitat sensor positions, metres.
        rotations: ``(T, 4)`` Habitat quaternions ``(x, y, z, w)``.

    Returns:
        ``rgb`` (T, 3, H, W) uint8, ``depth`` (T, H, W) float32 metres (the stored depth times
        :data:`~t4m.constants.HABITAT_MAX_DEPTH`, 0 = no depth) and ``pose`` (T, 4, 4) float32 OpenCV
        camera-to-world.
    """
    depth = np.asarray(depth, dtype=np.float32) * HABITAT_MAX_DEPTH
    pose = habitat_to_camera_to_world(
        torch.from_numpy(np.asarray(positions, dtype=np.float64)),
        torch.from_numpy(np.asarray(rotations, dtype=np.float64)),
    )
    out = Frames(depth=torch.from_numpy(depth), pose=pose.float())
    if rgb is not None:
        out["rgb"] = torch.from_numpy(np.asarray(rgb)).permute(0, 3, 1, 2).contiguous()
    return out


def as_stored(rgb: torch.Tensor, depth: torch.Tensor, pose: torch.Tensor) -> Frames:
    """What the loaders will read of frames once written: :func:`decode_frames` of :func:`encode_frames`.

    Args:
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` metres.
        pose: ``(T, 4, 4)`` OpenCV camera-to-world.
    """
    stored = encode_frames(depth, pose)
    return decode_frames(
        rgb.detach().cpu().numpy(),
        stored[DEPTH.key],
        stored[SENSOR_POSITIONS.key],
        stored[SENSOR_ROTATIONS.key],
    )


def read_frames(
    file: h5py.File, frames: slice = slice(None), rgb: bool = True, labels: bool = True
) -> Frames:
    """Frames ``frames`` of an open crop or tour file (:func:`decode_frames` of its stored datasets).

    ``rgb=False`` leaves the images unread (the two-stage pipeline trains on stored features instead),
    ``labels=False`` the per-pixel labels (only the egocentric pipelines use them).

    Returns:
        :func:`decode_frames`'s ``rgb`` (unless ``rgb=False``), ``depth`` and ``pose``, plus ``semantic``
        (t, H, W) per-pixel labels as stored (uint8) where the file stores them and ``labels`` is true (the
        frames' ground truth, written by the procedural world and the mesh renderer).

    Raises:
        KeyError: a dataset is missing; ValueError: a rotation is not a unit quaternion (beyond
            :data:`QUATERNION_TOLERANCE`, so the pose would not be a rotation), naming the frame. Callers
            turn both into an error naming the file.
    """
    rotations = np.asarray(file[SENSOR_ROTATIONS.key][frames], dtype=np.float64)
    norms = np.linalg.norm(rotations, axis=-1)
    off = np.flatnonzero(~(np.abs(norms - 1) <= QUATERNION_TOLERANCE))
    if off.size:
        first = (frames.start or 0) + int(off[0])
        raise ValueError(
            f"'sensor_rotations' of frame {first} has norm {norms[off[0]]:.4g}, not a unit quaternion, so "
            f"its pose is not a rotation ({off.size} such frames); `t4m-data check` lists them all."
        )
    positions = file[SENSOR_POSITIONS.key][frames]
    images = file[RGB.key][frames] if rgb else None
    out = decode_frames(images, file[DEPTH.key][frames], positions, rotations)
    if labels and SEMANTIC.key in file:
        out["semantic"] = torch.from_numpy(np.asarray(file[SEMANTIC.key][frames]))
    return out


def file_intrinsics(file: h5py.File, height: int, width: int) -> torch.Tensor:
    """(3, 3) float32 pinhole matrix (pixels): the file's ``intrinsics``, else SMNet's preset for H x W."""
    if INTRINSICS.key in file:
        return torch.from_numpy(np.asarray(file[INTRINSICS.key], dtype=np.float32))
    return smnet_intrinsics(height, width)
