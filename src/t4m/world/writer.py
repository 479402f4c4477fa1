"""Write generated crops of the procedural world in SMNet's training-data layout plus t4m's extensions.

Per crop ``smnet_training_data/{env}_{k}.h5`` (written through :mod:`t4m.layout`):

- ``rgb`` ``(T, H, W, 3)`` uint8; ``depth`` ``(T, H, W)`` float32 z-depth divided by Habitat's 10 m;
- ``sensor_positions`` ``(T, 3)`` float32 metres and ``sensor_rotations`` ``(T, 4)`` float32 quaternions
  ``(x, y, z, w)`` of Habitat's OpenGL-style camera (:func:`t4m.geometry.camera_to_world_to_habitat`);
- t4m extensions: ``map_world_shift`` ``(3,)`` float64 metres, ``semantic`` ``(T, H, W)`` uint8 per-pixel
  labels, ``intrinsics`` ``(3, 3)`` float32 pixels, and the scalar attribute ``map_resolution`` (metres).

Per dataset: ``smnet_training_data_semmap.h5`` with ``semantic_maps`` ``(N, Hm, Wm)`` int32 and
``observed_masks`` ``(N, Hm, Wm)`` bool, row ``i`` belonging to the file named by row ``i`` of
``smnet_training_data_semmap.json`` (:func:`t4m.layout.write_semmaps`).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import torch

from t4m.layout import write_frames

__all__ = ["Crop", "read_crop", "write_crop"]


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


def write_crop(path: str | Path, crop: Crop, compression: str | None = "gzip") -> None:
    """Write one crop file (frames, Habitat sensor states and t4m extensions)."""
    write_frames(
        path,
        crop.rgb,
        crop.depth,
        crop.pose,
        intrinsics=crop.intrinsics,
        semantic=crop.label,
        extra={"map_world_shift": crop.world_shift.to(torch.float64).numpy()},
        attrs={"map_resolution": float(crop.resolution), "map_size": np.asarray(crop.semmap.shape, np.int64)},
        compression=compression,
    )


def read_crop(path: str | Path) -> dict[str, np.ndarray | float]:
    """Read a crop file back: every dataset as a numpy array, plus ``map_resolution`` (metres)."""
    with h5py.File(path, "r") as f:
        out: dict[str, np.ndarray | float] = {key: f[key][()] for key in f}
        out["map_resolution"] = float(f.attrs["map_resolution"])
    return out
