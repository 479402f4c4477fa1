"""Matterport3D in SMNet's / Trans4Map's published layout: training crops, scene splits, Replica test scenes.

Files read under the dataset folder (docs/data.md):

- ``smnet_training_data/{env}_{k}.h5``: the crops (frames and Habitat sensor states; see
  :class:`~t4m.data.smnet.SMNetCrops`). A crop belongs to a split when its scene ``env`` (the first two
  ``_``-separated parts of its name) is one of the split's scenes in ``envs_splits.json``.
- ``smnet_training_data_semmap.h5`` / ``.json``: the ground-truth crops and the file name of each row.
- ``info_training_data_crops.json``: ``{"{env}_{k}.h5": {"dim": [min_y, max_y, min_x, max_x]}}``, where each
  crop sits in its floor map (cells, max inclusive). With the floor's ``map_world_shift`` from
  ``semmap_GT_info.json`` it gives the crop's world shift, which the online projection needs:
  ``floor shift + [min_x * res, 0, min_y * res]``.
- ``smnet_training_data_maxHIndices_{split}/{env}_{k}.h5``: the precomputed projection (``indices`` ranks
  of the winning inlier pixels, ``masks_outliers``), converted to flat pixel indices
  (:func:`t4m.compat.maxh.published_indices_to_pixels`) when ``projection="precomputed"``.
- ``envs_splits.json`` and ``semmap_GT_info.json`` at the root, else the package copies
  (:mod:`t4m.data.reference`).

The test split is evaluated on whole floors (``tours/``, :class:`t4m.data.tours.WholeFloorTours`): the data
modules expose ``root``, ``resolution``, ``exclude_labels`` and :meth:`~Matterport3DDataModule.split_envs`
for that.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from t4m.compat.maxh import published_indices_to_pixels
from t4m.constants import CEILING_MARGIN, FIREPLACE
from t4m.data.datamodule import CropsDataModule
from t4m.data.reference import (
    FLOOR_INFO_FILE,
    SPLITS,
    SPLITS_INFO_FILE,
    FloorMap,
    read_floor_maps,
    read_scene_splits,
)
from t4m.data.smnet import DatasetFormatError, SMNetCrops
from t4m.files import build_once
from t4m.geometry import project_to_map
from t4m.layout import (
    CROP_INFO_FILE,
    CROPS_DIR,
    MAXH_PREFIX,
    TOURS_DIR,
    Sample,
    crop_env,
    floor_crop_shift,
    maxh_path,
)
from t4m.layout.schema import MAXH_INDICES, MAXH_OUTLIERS

__all__ = [
    "CROP_INFO_FILE",
    "MAXH_PREFIX",
    "PROJECTIONS",
    "TOURS_DIR",
    "Matterport3DCrops",
    "Matterport3DDataModule",
    "Matterport3DFixtureDataModule",
    "ReplicaDataModule",
    "crop_env",
    "floor_crop_shift",
    "maxh_path",
    "read_crop_info",
    "read_maxh_pixels",
]

PROJECTIONS = ("online", "precomputed")
_SMNET_DATA = (
    "SMNet's Matterport3D training data (smnet_training_data/, the semmap files and "
    f"{CROP_INFO_FILE}); `t4m-data synth-mp3d ROOT` writes a small synthetic stand-in"
)


def read_crop_info(root: str | Path) -> dict[str, tuple[int, int, int, int]]:
    """``{crop name: (min_y, max_y, min_x, max_x)}`` of ``{root}/info_training_data_crops.json``."""
    path = Path(root) / CROP_INFO_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: crops without a stored map_world_shift need their place in the floor "
            "map ({'{env}_{k}.h5': {'dim': [min_y, max_y, min_x, max_x]}}, written by SMNet's build_crops)."
        )
    try:
        raw = json.loads(path.read_text())
        return {Path(file).stem: tuple(int(v) for v in entry["dim"]) for file, entry in raw.items()}
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as err:
        raise DatasetFormatError(
            f"{path} is not in the layout {{'{{env}}_{{k}}.h5': {{'dim': [min_y, max_y, min_x, max_x]}}}}: "
            f"{type(err).__name__}: {err}"
        ) from err


def read_maxh_pixels(path: str | Path, frames: int | None, map_size: Sequence[int]) -> torch.Tensor:
    """Precomputed winners of a maxH file as flat pixel indices.

    Args:
        path: a ``smnet_training_data_maxHIndices_{split}/{env}_{k}.h5`` file.
        frames: leading frames to read (None: all).
        map_size: ``(Hm, Wm)`` cells the indices must cover.

    Returns:
        ``(T, Hm * Wm)`` long, flat pixel index ``v * W + u`` of each cell's winning pixel per frame, -1 none.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"maxH file not found: {path}. data.projection=precomputed reads SMNet's "
            f"{MAXH_PREFIX}{{split}}/ folders; set data.projection=online to project the depth instead."
        )
    t = slice(0, frames)
    try:
        with h5py.File(path, "r") as f:
            indices = torch.from_numpy(np.asarray(f[MAXH_INDICES.key][t]))
            outliers = torch.from_numpy(np.asarray(f[MAXH_OUTLIERS.key][t], dtype=bool))
    except (OSError, KeyError) as err:
        raise DatasetFormatError(f"Cannot read {path}: {err} (needs 'indices' and 'masks_outliers')") from err
    cells = int(map_size[0]) * int(map_size[1])
    if indices.ndim != 2 or indices.shape[1] != cells:
        raise DatasetFormatError(
            f"{path}: 'indices' has shape {tuple(indices.shape)}, expected (T, {cells}) for data.map_size "
            f"{tuple(map_size)}; set data.map_size to the size the maxH files were made for."
        )
    if frames is not None and indices.shape[0] < frames:
        raise DatasetFormatError(f"{path} holds {indices.shape[0]} frames, data.frames asks for {frames}.")
    try:
        return published_indices_to_pixels(indices, outliers)
    except ValueError as err:
        raise DatasetFormatError(f"{path}: {err}") from err


class Matterport3DCrops(SMNetCrops):
    """SMNet's Matterport3D training crops (:class:`~t4m.data.smnet.SMNetCrops` samples, plus ``indices``).

    Args:
        root: dataset folder.
        names: crop names ``{env}_{k}``.
        split: the split the crops belong to (names the maxH folder).
        frames: leading frames per crop (4 or 20 in the published training; None: all).
        projection: ``"online"`` (the model projects depth itself) or ``"precomputed"`` (samples carry
            ``indices`` (T, Hm * Wm) long flat pixel indices from the maxH files).
        resolution: metres per cell (places crops in their floors).
        map_size: ``(Hm, Wm)`` crop cells.
        ceiling_margin: metres above the camera beyond which points are outliers (only used to compute
            ``observed`` when the ground-truth file stores none).

    ``world_shift`` (3,) float32 = the floor's ``map_world_shift`` + crop offset * resolution
    (:func:`floor_crop_shift`) unless the crop file stores ``map_world_shift``. ``observed`` comes from the
    ground-truth file's ``observed_masks``; without them, from the indices or the online projection.
    """

    def __init__(
        self,
        root: str | Path,
        names: Sequence[str],
        split: str,
        frames: int | None = 4,
        projection: str = "online",
        resolution: float = 0.02,
        map_size: Sequence[int] = (250, 250),
        ceiling_margin: float = CEILING_MARGIN,
    ) -> None:
        super().__init__(root, names, frames=frames, world_shift=self._world_shift)
        if projection not in PROJECTIONS:
            raise ValueError(f"data.projection must be one of {PROJECTIONS}, got {projection!r}.")
        self.split = split
        self.projection = projection
        self.resolution = float(resolution)
        self.map_size = (int(map_size[0]), int(map_size[1]))
        self.ceiling_margin = float(ceiling_margin)

    @cached_property
    def crop_info(self) -> dict[str, tuple[int, int, int, int]]:
        """``{name: (min_y, max_y, min_x, max_x)}`` of ``info_training_data_crops.json`` (read once)."""
        return read_crop_info(self.root)

    @cached_property
    def floors(self) -> dict[str, FloorMap]:
        """Floor geometry of ``semmap_GT_info.json`` (the root's, else the package copy)."""
        return read_floor_maps(self.root)

    def _world_shift(self, name: str) -> torch.Tensor:
        if name not in self.crop_info:
            raise DatasetFormatError(
                f"{self.root / CROP_INFO_FILE} has no entry for {name}.h5: every crop needs its 'dim' "
                "(place in the floor map) unless its file stores map_world_shift."
            )
        env = crop_env(name)
        if env not in self.floors:
            source = self.root / FLOOR_INFO_FILE
            where = str(source) if source.is_file() else f"the package copy of {FLOOR_INFO_FILE}"
            raise DatasetFormatError(
                f"scene {env} of crop {name} has no floor map in {where}; put a {FLOOR_INFO_FILE} with it "
                f"in {self.root}."
            )
        min_y, max_y, min_x, max_x = self.crop_info[name]
        size = (max_y - min_y + 1, max_x - min_x + 1)
        if size != self.map_size:
            raise DatasetFormatError(
                f"{CROP_INFO_FILE} places {name} on {size} cells (dim {[min_y, max_y, min_x, max_x]}, max "
                f"inclusive) but data.map_size is {self.map_size}; set data.map_size to the crop size."
            )
        return floor_crop_shift(self.floors[env].world_shift, min_y, min_x, self.resolution)

    def extend(self, sample: Sample, i: int) -> Sample:
        if self.projection == "precomputed":
            path = maxh_path(self.root, self.split, self.names[i])
            indices = read_maxh_pixels(path, self.frames, self.map_size)
            frames, height, width = sample["depth"].shape
            if indices.shape[0] > frames:
                indices = indices[:frames]
            if indices.shape[0] != frames:
                raise DatasetFormatError(
                    f"{path} holds {indices.shape[0]} frames but its crop {frames}; they must match."
                )
            if bool((indices >= height * width).any()):
                raise DatasetFormatError(f"{path} indexes pixels beyond the crop's {height}x{width} frames.")
            sample["indices"] = indices
        return sample

    def observed_without_mask(self, sample: Sample, path: Path) -> torch.Tensor:
        if "indices" in sample:
            return (sample["indices"] >= 0).any(dim=0).view(self.map_size)
        projection = project_to_map(
            sample["depth"][None],
            sample["intrinsics"],
            sample["pose"][None],
            sample["world_shift"][None],
            self.map_size,
            self.resolution,
            self.ceiling_margin,
        )
        return projection.observed[0]


class Matterport3DDataModule(CropsDataModule):
    """Train / val loaders over SMNet's Matterport3D crops; whole-floor test scenes for ``t4m-eval``.

    Args:
        root: dataset folder in SMNet's layout (module docstring).
        frames: leading frames per crop: 4 (Trans4Map's default) or 20 (all); None reads all.
        projection: ``"online"`` (the model projects depth with data.resolution) or ``"precomputed"``
            (SMNet's maxH files, samples carry ``indices``).
        batch_size: crops per batch and process.
        num_workers: DataLoader worker processes.
        map_size: (Hm, Wm) crop cells (250 x 250 for the real data).
        resolution: metres per cell (0.02 for the real data).
        augment: photometric training augmentation (``data.augment``, see :mod:`t4m.data.augment`); applied
            on the device in :meth:`on_after_batch_transfer`, to training batches only.
        skip_bad: leave out the crops ``t4m-data check`` finds problems in (see :class:`CropsDataModule`).
        exclude_labels: labels the evaluation leaves out of the metric means (none on Matterport3D).
        ceiling_margin: metres above the camera beyond which points are outliers (observed-mask fallback).
    """

    def __init__(
        self,
        root: str | Path,
        frames: int | None = 4,
        projection: str = "online",
        batch_size: int = 4,
        num_workers: int = 0,
        map_size: Sequence[int] = (250, 250),
        resolution: float = 0.02,
        augment: Mapping[str, Any] | None = None,
        skip_bad: bool = False,
        exclude_labels: Sequence[int] = (),
        ceiling_margin: float = CEILING_MARGIN,
    ) -> None:
        if projection not in PROJECTIONS:
            raise ValueError(f"data.projection must be one of {PROJECTIONS}, got {projection!r}.")
        if frames is not None and (isinstance(frames, bool) or int(frames) < 1):
            raise ValueError(
                f"data.frames must be a positive number of frames (4 or 20) or null, got {frames!r}."
            )
        super().__init__(
            root,
            frames=frames,
            batch_size=batch_size,
            num_workers=num_workers,
            map_size=tuple(int(s) for s in map_size),
            resolution=resolution,
            skip_bad=skip_bad,
            augment=augment,
        )
        self.projection = projection
        self.exclude_labels = tuple(int(label) for label in exclude_labels)
        self.ceiling_margin = float(ceiling_margin)

    # -- scenes and crops ----------------------------------------------------------------------------

    def split_envs(self, split: str) -> list[str]:
        """Scene names of ``split`` (``envs_splits.json`` of the root, else the package copy)."""
        if split not in SPLITS:
            raise KeyError(f"Unknown split '{split}'; choose one of {list(SPLITS)}.")
        return list(read_scene_splits(self.root)[split])

    def crop_names(self, split: str) -> list[str]:
        """Crops in ``smnet_training_data/`` whose scene is one of the split's (sorted)."""
        envs = set(self.split_envs(split))
        folder = self.root / CROPS_DIR
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder} not found. data.root must hold {_SMNET_DATA}.")
        names = sorted(p.stem for p in folder.glob("*.h5") if crop_env(p.stem) in envs)
        if not names:
            if split == "test":
                raise ValueError(
                    f"{folder} has no crops of the test scenes: Matterport3D's test split is evaluated on "
                    f"whole floors ({self.root / TOURS_DIR}/): run `t4m-eval data=... split=test`."
                )
            source = self.root / SPLITS_INFO_FILE
            where = str(source) if source.is_file() else f"the package copy of {SPLITS_INFO_FILE}"
            raise ValueError(
                f"{folder} holds no crops of the {len(envs)} '{split}' scenes of {where} "
                f"(e.g. {sorted(envs)[:3]}); crop files are named {{env}}_{{k}}.h5."
            )
        return names

    def split_names(self) -> dict[str, list[str]]:
        """``{split: crop names}`` for the splits that have crops."""
        out = {}
        for split in SPLITS:
            try:
                out[split] = self.crop_names(split)
            except ValueError:
                continue
        return out

    def make_dataset(self, split: str, names: list[str]) -> Matterport3DCrops:
        return Matterport3DCrops(
            self.root,
            names,
            split=split,
            frames=self.frames,
            projection=self.projection,
            resolution=self.resolution,
            map_size=self.map_size,
            ceiling_margin=self.ceiling_margin,
        )


class Matterport3DFixtureDataModule(Matterport3DDataModule):
    """A small synthetic stand-in for Matterport3D in the published layout, written on first use.

    Args:
        preset: world preset of the frames and crops (``tiny``: 96x128 frames, 100x100 cells of 5 cm).
        seed: world seed.
        envs: scenes per split, e.g. ``{"train": 1, "val": 1, "test": 1}``.
        crops_per_env: training crops per train/val scene.
        tour_frames: frames of each scene's whole-floor tour.
        crop_frames: frames stored per crop (None: the preset's).
        Other arguments as :class:`Matterport3DDataModule`.

    See :func:`t4m.world.mp3d_like.write_mp3d_like` (also ``t4m-data synth-mp3d ROOT``).
    """

    def __init__(
        self,
        root: str | Path,
        preset: str = "tiny",
        seed: int = 0,
        envs: Mapping[str, int] | None = None,
        crops_per_env: int = 2,
        tour_frames: int = 12,
        crop_frames: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(root, **kwargs)
        self.fixture = {
            "preset": preset,
            "envs": dict(envs) if envs is not None else {"train": 1, "val": 1, "test": 1},
            "crops_per_env": int(crops_per_env),
            "tour_frames": int(tour_frames),
            "seed": int(seed),
            "crop_frames": None if crop_frames is None else int(crop_frames),
        }

    def prepare_data(self) -> None:
        write_fixture(self.root, self.fixture)


def write_fixture(root: Path, fixture: Mapping[str, Any]) -> None:
    """Write the Matterport3D-like folder ``fixture`` describes (:func:`t4m.world.mp3d_like.write_mp3d_like`
    arguments) at ``root`` unless it is complete; concurrent processes write it once."""
    from t4m.world.mp3d_like import mp3d_like_is_complete, write_mp3d_like

    build_once(
        root,
        lambda: mp3d_like_is_complete(root, **fixture),
        lambda: write_mp3d_like(root, **fixture),
    )


class ReplicaDataModule(Matterport3DDataModule):
    """Replica: test-only whole-floor scenes (models are trained on Matterport3D and tested here).

    The scenes are those with a tour in ``{root}/tours/`` except ``exclude_envs`` (the published evaluation
    leaves out ``room_2``); ``semmap_GT_info.json`` at the root gives their floor maps. Label 5 (fireplace)
    is removed from every metric (``exclude_labels``). Asking for the train or val split raises.

    Args:
        exclude_envs: scenes left out of the test split (default ``("room_2",)``, as published).
        fixture: ``None`` (the real Replica scenes), or the :func:`t4m.world.mp3d_like.write_mp3d_like`
            arguments of a generated stand-in written at ``root`` on first use (``debug=smoke``'s Replica).
        Others as :class:`Matterport3DDataModule` (``exclude_labels`` defaults to ``[5]``).
    """

    def __init__(
        self,
        root: str | Path,
        exclude_labels: Sequence[int] = (FIREPLACE,),
        exclude_envs: Sequence[str] = ("room_2",),
        fixture: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(root, exclude_labels=exclude_labels, **kwargs)
        self.exclude_envs = tuple(exclude_envs)
        self.fixture = None if fixture is None else dict(fixture)

    def prepare_data(self) -> None:
        if self.fixture is not None:
            write_fixture(self.root, self.fixture)

    def _test_only(self, split: str) -> None:
        if split != "test":
            raise ValueError(
                f"Replica is test-only (no '{split}' split): train on Matterport3D (data=mp3d), then "
                "evaluate the checkpoint here with `t4m-eval data=replica split=test ckpt_path=...`."
            )

    def split_envs(self, split: str) -> list[str]:
        """The scenes with a tour in ``tours/``, without ``exclude_envs`` (test only)."""
        self._test_only(split)
        folder = self.root / TOURS_DIR
        found = sorted(p.stem for p in folder.glob("*.h5")) if folder.is_dir() else []
        envs = [env for env in found if env not in self.exclude_envs]
        if not envs:
            raise FileNotFoundError(
                f"No Replica tours under {folder}: the test scenes are the tours/{{env}}.h5 files (with "
                f"semmap/{{env}}.h5, observed_masks/{{env}}.h5 and {FLOOR_INFO_FILE} in {self.root})."
            )
        return envs

    def crop_names(self, split: str) -> list[str]:
        self._test_only(split)
        raise ValueError(
            f"Replica has no training crops: its test scenes are evaluated on whole floors "
            f"({self.root / TOURS_DIR}/); run `t4m-eval data=replica split=test ckpt_path=...`."
        )

    def split_names(self) -> dict[str, list[str]]:
        return {}
