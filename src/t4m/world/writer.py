"""Write generated crops to disk in SMNet's training-data layout (CONVENTIONS.md, "SMNet / Trans4Map data
layout"), plus t4m's extensions.

Per crop ``smnet_training_data/{env}_{k}.h5``:

- ``rgb`` ``(T, H, W, 3)`` uint8; ``depth`` ``(T, H, W)`` float32 z-depth divided by Habitat's 10 m;
- ``sensor_positions`` ``(T, 3)`` float32 metres and ``sensor_rotations`` ``(T, 4)`` float32 quaternions
  ``(x, y, z, w)`` of Habitat's OpenGL-style camera (:func:`t4m.geometry.camera_to_world_to_habitat`);
- t4m extensions: ``map_world_shift`` ``(3,)`` float64 metres, ``semantic`` ``(T, H, W)`` uint8 per-pixel
  labels, ``intrinsics`` ``(3, 3)`` float32 pixels, and the scalar attribute ``map_resolution`` (metres).

Per dataset: ``smnet_training_data_semmap.h5`` with ``semantic_maps`` ``(N, Hm, Wm)`` int32 and
``observed_masks`` ``(N, Hm, Wm)`` bool, row ``i`` belonging to the file named by row ``i`` of
``smnet_training_data_semmap.json``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import torch

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.geometry import camera_to_world_to_habitat

__all__ = [
    "CROP_DIR",
    "SEMMAP_FILE",
    "SEMMAP_INDEX",
    "Crop",
    "encode_frames",
    "read_crop",
    "read_semmaps",
    "write_crop",
    "write_json",
    "write_semmaps",
]

CROP_DIR = "smnet_training_data"
SEMMAP_FILE = "smnet_training_data_semmap.h5"
SEMMAP_INDEX = "smnet_training_data_semmap.json"


class Crop(NamedTuple):
    """One generated training sample.

    Attributes:
        name: file stem ``{env}_{k}``.
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` float32 z-depth in metres (0 = none, at most 10 m).
        label: ``(T, H, W)`` long per-pixel labels.
        pose: ``(T, 4, 4)`` float32 OpenCV camera-to-world matrices.
        intrinsics: ``(3, 3)`` float32 pixels.
        world_shift: ``(3,)`` float64 metres, world ``[x, y, z]`` of map cell (0, 0).
        resolution: metres per map cell.
        semmap: ``(Hm, Wm)`` long ground-truth top-down labels.
        observed: ``(Hm, Wm)`` bool cells seen by the frames.
    """

    name: str
    rgb: torch.Tensor
    depth: torch.Tensor
    label: torch.Tensor
    pose: torch.Tensor
    intrinsics: torch.Tensor
    world_shift: torch.Tensor
    resolution: float
    semmap: torch.Tensor
    observed: torch.Tensor


def encode_frames(depth: torch.Tensor, pose: torch.Tensor) -> dict[str, np.ndarray]:
    """Depth and poses as SMNet's files store them (the inverse of :func:`t4m.data.smnet.read_frames`).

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
        "depth": depth.astype(np.float32),
        "sensor_positions": positions.numpy().astype(np.float32),
        "sensor_rotations": rotations.numpy().astype(np.float32),
    }


def write_crop(path: str | Path, crop: Crop, compression: str | None = "gzip") -> None:
    """Write one crop file (frames, Habitat sensor states and t4m extensions)."""
    stored = encode_frames(crop.depth, crop.pose)
    height, width = crop.depth.shape[-2:]
    options = {"compression": compression, "compression_opts": 1} if compression == "gzip" else {}
    with h5py.File(path, "w") as f:
        f.create_dataset("rgb", data=crop.rgb.numpy(), chunks=(1, height, width, 3), **options)
        f.create_dataset("depth", data=stored["depth"], chunks=(1, height, width), **options)
        f.create_dataset("sensor_positions", data=stored["sensor_positions"])
        f.create_dataset("sensor_rotations", data=stored["sensor_rotations"])
        f.create_dataset("map_world_shift", data=crop.world_shift.to(torch.float64).numpy())
        f.create_dataset(
            "semantic", data=crop.label.numpy().astype(np.uint8), chunks=(1, height, width), **options
        )
        f.create_dataset("intrinsics", data=crop.intrinsics.numpy().astype(np.float32))
        f.attrs["map_resolution"] = float(crop.resolution)
        f.attrs["map_size"] = np.asarray(crop.semmap.shape, dtype=np.int64)


def read_crop(path: str | Path) -> dict[str, np.ndarray | float]:
    """Read a crop file back: every dataset as a numpy array, plus ``map_resolution`` (metres)."""
    with h5py.File(path, "r") as f:
        out: dict[str, np.ndarray | float] = {key: f[key][()] for key in f}
        out["map_resolution"] = float(f.attrs["map_resolution"])
    return out


def write_semmaps(path: str | Path, semmaps: np.ndarray, observed: np.ndarray) -> None:
    """Write ``semantic_maps`` ``(N, Hm, Wm)`` int32 and ``observed_masks`` ``(N, Hm, Wm)`` bool."""
    if semmaps.shape != observed.shape or semmaps.ndim != 3:
        raise ValueError(
            f"semmaps and observed must both be (N, Hm, Wm), got {semmaps.shape} and {observed.shape}"
        )
    chunks = (1, *semmaps.shape[1:]) if semmaps.shape[0] else None
    with h5py.File(path, "w") as f:
        f.create_dataset("semantic_maps", data=semmaps.astype(np.int32), chunks=chunks, compression="gzip")
        f.create_dataset("observed_masks", data=observed.astype(bool), chunks=chunks, compression="gzip")


def read_semmaps(path: str | Path, rows: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read rows (all by default) of a semmap file: ``(n, Hm, Wm)`` int32 maps and bool observed masks."""
    with h5py.File(path, "r") as f:
        if rows is None:
            return f["semantic_maps"][()], f["observed_masks"][()]
        index = list(rows)
        maps = (
            np.stack([f["semantic_maps"][i] for i in index])
            if index
            else np.zeros((0, *f["semantic_maps"].shape[1:]), np.int32)
        )
        masks = np.stack([f["observed_masks"][i] for i in index]) if index else np.zeros(maps.shape, bool)
        return maps, masks


def write_json(path: str | Path, value: object) -> None:
    """Write JSON atomically (a temporary file in the same folder, then a rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(value, indent=1) + "\n")
    os.replace(tmp, path)
