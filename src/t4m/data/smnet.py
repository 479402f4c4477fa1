"""Reader for training crops in the SMNet / Trans4Map HDF5 layout (see docs/data.md).

One reader serves the embedded synthetic world and real Matterport3D crops: both are stored as
``smnet_training_data/{env}_{k}.h5`` files plus ``smnet_training_data_semmap.h5`` with the
ground-truth crops, whose rows are named by ``smnet_training_data_semmap.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from t4m.layout import (
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    Sample,
    crop_path,
    file_intrinsics,
    read_frames,
)
from t4m.layout.schema import MAP_WORLD_SHIFT, OBSERVED_MASKS, SEMANTIC_MAPS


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
        world_shift: ``name -> (3,) float32`` metres, the world position of cell (0, 0) of a crop whose file
            has no ``map_world_shift`` (real SMNet crops: their floor's shift plus the crop offset, see
            :class:`t4m.data.mp3d.Matterport3DCrops`); a file's own ``map_world_shift`` always wins.
        pixel_labels: read the frames' per-pixel labels where the files store them (attribute of the same
            name; the data modules turn it off for pipelines that do not train on them).

    Subclasses add keys with :meth:`extend` and supply ``observed`` for ground-truth files without
    ``observed_masks`` with :meth:`observed_without_mask`.

    A sample is a :class:`t4m.layout.Sample`: ``rgb`` (T, 3, H, W) uint8, ``depth`` (T, H, W) float32
    metres (0 = no depth), ``pose`` (T, 4, 4) float32 camera-to-world (OpenCV camera), ``intrinsics`` (3, 3)
    float32, ``world_shift`` (3,) float32 metres, ``semmap`` (Hm, Wm) int64, ``observed`` (Hm, Wm) bool and
    ``name``; crops that store per-pixel labels (the procedural world, the Matterport3D-like fixture, renders
    of meshes) add ``semantic`` (T, H, W) uint8 with ``pixel_labels``: the frames' ground truth, which the
    egocentric pipelines train on.
    """

    def __init__(
        self,
        root: str | Path,
        names: Sequence[str],
        frames: int | None = None,
        world_shift: Callable[[str], torch.Tensor] | None = None,
        pixel_labels: bool = True,
    ) -> None:
        self.root = Path(root)
        self.pixel_labels = pixel_labels
        self.world_shift_of = world_shift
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
        """Yield ``(semmap (Hm, Wm) int64, observed (Hm, Wm) bool)`` of every crop; frames are read only when
        the ground-truth file has no ``observed_masks``."""
        with h5py.File(self.root / SEMMAP_FILE, "r") as f:
            maps = f[SEMANTIC_MAPS.key]
            masks = f.get(OBSERVED_MASKS.key)
            for i, row in enumerate(self.rows):
                observed = (
                    torch.from_numpy(np.asarray(masks[row], dtype=bool))
                    if masks is not None
                    else self[i]["observed"]  # no stored mask: the frames say what is observed
                )
                yield torch.from_numpy(np.asarray(maps[row], dtype=np.int64)), observed

    def crop_path(self, name: str) -> Path:
        """``{root}/smnet_training_data/{name}.h5``."""
        return crop_path(self.root, name)

    def __getitem__(self, i: int) -> Sample:
        return self.read(i)

    def read(self, i: int, rgb: bool = True) -> Sample:
        """Sample ``i``; ``rgb=False`` leaves the images unread (and out of the sample)."""
        name = self.names[i]
        path = _require(self.crop_path(name), "crop file")
        t = slice(0, self.frames)
        try:
            with h5py.File(path, "r") as f:
                frames = read_frames(f, t, rgb=rgb, labels=self.pixel_labels)
                intrinsics = file_intrinsics(f, *frames["depth"].shape[-2:])
                stored_shift = f.get(MAP_WORLD_SHIFT.key)
                shift = np.asarray(stored_shift, dtype=np.float32) if stored_shift is not None else None
            with h5py.File(self.root / SEMMAP_FILE, "r") as f:
                semmap = np.asarray(f[SEMANTIC_MAPS.key][self.rows[i]], dtype=np.int64)
                masks = f.get(OBSERVED_MASKS.key)
                observed = np.asarray(masks[self.rows[i]], dtype=bool) if masks is not None else None
        except (OSError, KeyError, ValueError) as err:
            raise DatasetFormatError(f"Cannot read {path}: {err}") from err
        if self.frames is not None and frames["depth"].shape[0] < self.frames:
            raise DatasetFormatError(
                f"{path} holds {frames['depth'].shape[0]} frames, data.frames asks for {self.frames}."
            )
        if shift is not None:
            world_shift = torch.from_numpy(shift)
        elif self.world_shift_of is not None:
            world_shift = self.world_shift_of(name)
        else:
            raise DatasetFormatError(
                f"{path} has no map_world_shift: training crops need the world position of their map. Real "
                "SMNet crops take it from info_training_data_crops.json and semmap_GT_info.json: read them "
                "with data=mp3d (t4m.data.mp3d.Matterport3DDataModule)."
            )
        sample = Sample(
            **frames,
            intrinsics=intrinsics,
            world_shift=world_shift,
            semmap=torch.from_numpy(semmap),
            observed=torch.from_numpy(observed if observed is not None else np.zeros(0, dtype=bool)),
            name=name,
        )
        sample = self.extend(sample, i)
        if observed is None:
            sample["observed"] = self.observed_without_mask(sample, path)
        return sample

    def extend(self, sample: Sample, i: int) -> Sample:
        """Hook for subclasses: add keys to sample ``i`` (here: unchanged)."""
        return sample

    def observed_without_mask(self, sample: Sample, path: Path) -> torch.Tensor:
        """``observed`` (Hm, Wm) bool of a crop whose ground-truth row has no stored mask."""
        raise DatasetFormatError(
            f"{self.root / SEMMAP_FILE} has no 'observed_masks' (needed for crop {path.name}); write the "
            "observed cells of each crop beside 'semantic_maps'."
        )
