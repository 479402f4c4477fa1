"""Reader for training crops in the SMNet / Trans4Map HDF5 layout (see CONVENTIONS.md).

One reader serves the embedded synthetic world and real Matterport3D crops: both are stored as
``smnet_training_data/{env}_{k}.h5`` files plus ``smnet_training_data_semmap.h5`` with the
ground-truth crops, whose rows are named by ``smnet_training_data_semmap.json``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.geometry import habitat_to_camera_to_world, smnet_intrinsics

CROPS_DIR = "smnet_training_data"
SEMMAP_FILE = "smnet_training_data_semmap.h5"
SEMMAP_INDEX_FILE = "smnet_training_data_semmap.json"


class DatasetFormatError(ValueError):
    """A dataset file is missing, unreadable or does not follow the SMNet layout."""


def _require(path: Path, what: str) -> Path:
    if not path.exists():
        raise FileNotFoundError(
            f"{what} not found: {path}. Check data.root, or build the synthetic world with `t4m-data synth`."
        )
    return path


def read_semmap_index(root: Path) -> dict[str, int]:
    """Map each crop name (file stem) to its row in ``smnet_training_data_semmap.h5``."""
    index_path = _require(root / SEMMAP_INDEX_FILE, "semantic-map index")
    with index_path.open() as f:
        names = json.load(f)
    return {Path(name).stem: row for row, name in enumerate(names)}


class SMNetCrops(Dataset):
    """Training crops: a sequence of frames and the ground-truth top-down map they observe.

    Args:
        root: dataset folder holding ``smnet_training_data/`` and the semmap files.
        names: crop names (``{env}_{k}``) to serve, in order.
        frames: number of leading frames to read per crop (the published training reads 4 or 20);
            ``None`` reads all of them.

    A sample is a dict with ``rgb`` (T, 3, H, W) uint8, ``depth`` (T, H, W) float32 metres (0 = no depth),
    ``pose`` (T, 4, 4) float32 camera-to-world (OpenCV camera), ``intrinsics`` (3, 3) float32,
    ``world_shift`` (3,) float32 metres, ``semmap`` (Hm, Wm) int64, ``observed`` (Hm, Wm) bool and ``name``;
    crops that store per-pixel labels (the synthetic world) add ``semantic`` (T, H, W) int64.
    """

    def __init__(self, root: str | Path, names: Sequence[str], frames: int | None = None) -> None:
        self.root = Path(root)
        self.names = list(names)
        if not self.names:
            raise ValueError(f"No crops to read under {self.root}: the split list is empty.")
        if frames is not None and frames < 1:
            raise ValueError(f"frames must be a positive number of frames or None, got {frames}.")
        self.frames = frames
        rows = read_semmap_index(self.root)
        missing = [n for n in self.names if n not in rows]
        if missing:
            raise DatasetFormatError(
                f"{len(missing)} crops have no ground-truth row in {self.root / SEMMAP_INDEX_FILE}, "
                f"e.g. {missing[:3]}."
            )
        self.rows = [rows[n] for n in self.names]
        _require(self.root / SEMMAP_FILE, "semantic-map file")

    def __len__(self) -> int:
        return len(self.names)

    def ground_truth(self) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """Yield ``(semmap (Hm, Wm) int64, observed (Hm, Wm) bool)`` of every crop, without reading frames."""
        with h5py.File(self.root / SEMMAP_FILE, "r") as f:
            maps, masks = f["semantic_maps"], f["observed_masks"]
            for row in self.rows:
                yield (
                    torch.from_numpy(np.asarray(maps[row], dtype=np.int64)),
                    torch.from_numpy(np.asarray(masks[row], dtype=bool)),
                )

    def crop_path(self, name: str) -> Path:
        return self.root / CROPS_DIR / f"{name}.h5"

    def __getitem__(self, i: int) -> dict[str, torch.Tensor | str]:
        name = self.names[i]
        path = _require(self.crop_path(name), "crop file")
        t = slice(0, self.frames)
        try:
            with h5py.File(path, "r") as f:
                rgb = np.asarray(f["rgb"][t])
                depth = np.asarray(f["depth"][t], dtype=np.float32) * HABITAT_MAX_DEPTH
                positions = np.asarray(f["sensor_positions"][t], dtype=np.float64)
                rotations = np.asarray(f["sensor_rotations"][t], dtype=np.float64)
                intrinsics = np.asarray(f["intrinsics"], dtype=np.float32) if "intrinsics" in f else None
                shift = np.asarray(f["map_world_shift"], dtype=np.float32) if "map_world_shift" in f else None
                semantic = np.asarray(f["semantic"][t], dtype=np.int64) if "semantic" in f else None
            with h5py.File(self.root / SEMMAP_FILE, "r") as f:
                semmap = np.asarray(f["semantic_maps"][self.rows[i]], dtype=np.int64)
                observed = np.asarray(f["observed_masks"][self.rows[i]], dtype=bool)
        except (OSError, KeyError) as err:
            raise DatasetFormatError(f"Cannot read {path}: {err}") from err
        if self.frames is not None and rgb.shape[0] < self.frames:
            raise DatasetFormatError(
                f"{path} holds {rgb.shape[0]} frames, data.frames asks for {self.frames}."
            )
        if shift is None:
            raise DatasetFormatError(
                f"{path} has no map_world_shift: training crops need the world position of their map."
            )
        height, width = depth.shape[-2:]
        pose = habitat_to_camera_to_world(torch.from_numpy(positions), torch.from_numpy(rotations))
        sample = {
            "rgb": torch.from_numpy(rgb).permute(0, 3, 1, 2).contiguous(),
            "depth": torch.from_numpy(depth),
            "pose": pose.float(),
            "intrinsics": torch.from_numpy(intrinsics)
            if intrinsics is not None
            else smnet_intrinsics(height, width),
            "world_shift": torch.from_numpy(shift),
            "semmap": torch.from_numpy(semmap),
            "observed": torch.from_numpy(observed),
            "name": name,
        }
        if semantic is not None:
            sample["semantic"] = torch.from_numpy(semantic)
        return sample
