"""File and folder names of SMNet's / Trans4Map's published data layout, and where a crop sits in its floor.

One place for the file names that the readers (:mod:`t4m.data`) and the writers (:mod:`t4m.world`,
:mod:`t4m.render`) share (docs/data.md, "A dataset folder"); the datasets inside the files are declared in
:mod:`t4m.layout.schema`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

__all__ = [
    "CROPS_DIR",
    "CROP_INFO_FILE",
    "CROP_SPLITS_FILE",
    "FLOOR_INFO_FILE",
    "FLOOR_SEMMAP_DIR",
    "MAXH_PREFIX",
    "OBSERVED_DIR",
    "SEMMAP_FILE",
    "SEMMAP_INDEX_FILE",
    "SPLITS",
    "SPLITS_INFO_FILE",
    "TOURS_DIR",
    "crop_env",
    "crop_path",
    "floor_crop_shift",
    "maxh_path",
    "scene_file",
]

SPLITS = ("train", "val", "test")
CROPS_DIR = "smnet_training_data"
"""Training crops ``{env}_{k}.h5``."""
SEMMAP_FILE = "smnet_training_data_semmap.h5"
"""Ground-truth crops ``semantic_maps`` (N, Hm, Wm) and ``observed_masks``."""
SEMMAP_INDEX_FILE = "smnet_training_data_semmap.json"
"""The crop file name of each row of :data:`SEMMAP_FILE`."""
CROP_INFO_FILE = "info_training_data_crops.json"
"""``{"{env}_{k}.h5": {"dim": [min_y, max_y, min_x, max_x]}}``: each crop's place in its floor map."""
MAXH_PREFIX = "smnet_training_data_maxHIndices_"
"""Folders ``{MAXH_PREFIX}{split}/`` of the precomputed projection of each crop."""
TOURS_DIR = "tours"
"""Whole-floor test tours ``{env}.h5`` (t4m's addition: the published code rendered them live)."""
FLOOR_SEMMAP_DIR = "semmap"
"""Whole-floor ground truth ``{env}.h5`` (``map_semantic``)."""
OBSERVED_DIR = "observed_masks"
"""Whole-floor observed masks ``{env}.h5`` (``observed_map``)."""
FLOOR_INFO_FILE = "semmap_GT_info.json"
"""Floor map geometry ``{env: {"dim": [W, _, H], "map_world_shift": [x, y, z], ...}}``."""
CROP_SPLITS_FILE = "splits.json"
"""t4m's crop lists of the procedural world ``{"train": [crop names], "val": [...], "test": [...]}``."""
SPLITS_INFO_FILE = "envs_splits.json"
"""Scene splits ``{"train_envs": [...], "val_envs": [...], "test_envs": [...]}``."""


def crop_env(name: str) -> str:
    """Scene ``{house}_{level}`` of a crop name or file name ``{house}_{level}_{k}[.h5]``."""
    return "_".join(Path(name).stem.split("_")[:2])


def crop_path(root: str | Path, name: str) -> Path:
    """``{root}/smnet_training_data/{name}.h5``."""
    return Path(root) / CROPS_DIR / f"{name}.h5"


def maxh_path(root: str | Path, split: str, name: str) -> Path:
    """``{root}/smnet_training_data_maxHIndices_{split}/{name}.h5``."""
    return Path(root) / f"{MAXH_PREFIX}{split}" / f"{name}.h5"


def scene_file(root: str | Path, folder: str, env: str) -> Path:
    """``{root}/{folder}/{env}.h5`` for the whole-floor folders (:data:`TOURS_DIR`, :data:`FLOOR_SEMMAP_DIR`,
    :data:`OBSERVED_DIR`)."""
    return Path(root) / folder / f"{env}.h5"


def floor_crop_shift(floor_shift: Sequence[float], min_y: int, min_x: int, resolution: float) -> torch.Tensor:
    """World shift of a crop placed at cell ``(min_y, min_x)`` of its floor map.

    Args:
        floor_shift: the floor's ``map_world_shift`` ``[x, y, z]`` metres (world position of its cell (0, 0)).
        min_y, min_x: the crop's first row (z) and column (x) in the floor map, cells.
        resolution: metres per cell.

    Returns:
        ``(3,)`` float32 metres ``[x + min_x * res, y, z + min_y * res]`` (summed in float64, then rounded
        once: the writers and the loader both call this, so their shifts agree to the bit).
    """
    x, y, z = (float(v) for v in floor_shift)
    return torch.tensor(
        [x + int(min_x) * resolution, y, z + int(min_y) * resolution], dtype=torch.float64
    ).float()
