"""LightningDataModules over crops stored in the SMNet layout."""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L

from t4m.data.augment import augment_batch, build_augment
from t4m.data.features import FeatureCrops
from t4m.data.loading import CropLoader, EmptyBatch, EpochSampler, ShardSampler, SkipUnreadable, run_seed
from t4m.data.smnet import DatasetFormatError, SMNetCrops
from t4m.data.validate import check_dataset
from t4m.files import build_once
from t4m.geometry import check_camera
from t4m.layout import (
    CROP_SPLITS_FILE,
    CROPS_DIR,
    FLOOR_SEMMAP_DIR,
    MAXH_PREFIX,
    OBSERVED_DIR,
    TOURS_DIR,
    Batch,
)

WHOLE_FLOOR_DIRS = (f"{TOURS_DIR}/", f"{FLOOR_SEMMAP_DIR}/", f"{OBSERVED_DIR}/")


class CropsDataModule(L.LightningDataModule):
    """Train / val / test loaders over a folder in the SMNet layout with a ``splits.json`` list.

    Args:
        root: dataset folder.
        frames: leading frames read per crop (``None``: all).
        batch_size: crops per batch and process (DDP multiplies it by the number of processes).
        num_workers: DataLoader worker processes.
        map_size: (Hm, Wm) cells the model predicts; checked against the stored ground truth.
        resolution: metres per cell (documentation of the data; the model's projector uses the same value).
        camera: the frames' camera model, ``"pinhole"`` (z-depth) or ``"equirect"`` (360-degree panoramas,
            range depth); documentation of the data as ``resolution``, which ``model/projector`` reads.
        skip_bad: check the folder first (as ``t4m-data check``) and leave out, with a warning that counts
            them, the crops whose files have problems; a crop that still fails to read during an epoch
            (corrupted after the check) is skipped too and counted in the epoch's log
            (``data/skipped_crops``). By default a bad crop raises, naming its file, when it is read.
        augment: photometric training augmentation (``data.augment``, see :mod:`t4m.data.augment`), applied
            on the device in :meth:`on_after_batch_transfer`, to training batches only; None: none.

    The train loader resumes mid-epoch from a checkpoint and draws epoch ``e``'s order from the run's seed
    plus ``e`` (:class:`t4m.data.loading.CropLoader`, :class:`~t4m.data.loading.EpochSampler`).
    """

    def __init__(
        self,
        root: str | Path,
        frames: int | None = None,
        batch_size: int = 4,
        num_workers: int = 0,
        map_size: tuple[int, int] = (250, 250),
        resolution: float = 0.02,
        skip_bad: bool = False,
        augment: Mapping[str, Any] | None = None,
        camera: str = "pinhole",
    ) -> None:
        super().__init__()
        self.root = Path(root)
        self.camera = check_camera(camera)
        self.frames = frames
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.map_size = tuple(map_size)
        self.resolution = resolution
        self.skip_bad = skip_bad
        self.augment = build_augment(augment)
        self.skipped: dict[str, list[str]] = {}
        self.datasets: dict[str, SMNetCrops] = {}
        self.stored_features: dict[str, dict[str, Path]] = {}

    def split_names(self) -> dict[str, list[str]]:
        path = self.root / CROP_SPLITS_FILE
        if not path.exists():
            raise FileNotFoundError(
                f"Split list not found: {path}. Each dataset folder needs a {CROP_SPLITS_FILE}."
            )
        with path.open() as f:
            return json.load(f)

    def crop_names(self, split: str) -> list[str]:
        """Names of the crops of ``split``, from ``splits.json`` (subclasses find them otherwise)."""
        splits = self.split_names()
        if split not in splits:
            raise KeyError(f"Split '{split}' not in {self.root / CROP_SPLITS_FILE}; it has {sorted(splits)}.")
        return list(splits[split])

    def make_dataset(self, split: str, names: list[str]) -> SMNetCrops:
        """The dataset serving ``names`` of ``split`` (subclasses return their own reader)."""
        return SMNetCrops(self.root, names, frames=self.frames)

    def dataset(self, split: str) -> SMNetCrops:
        """The crops of one split (``train``, ``val`` or ``test``), opened once."""
        if split not in self.datasets:
            names = self.crop_names(split)
            if self.skip_bad:
                names = self._usable(split, names)
            crops = self.make_dataset(split, names)
            stored = tuple(crops[0]["semmap"].shape)
            if stored != self.map_size:
                raise ValueError(
                    f"data.map_size is {self.map_size} but the crops in {self.root} hold {stored} maps; "
                    "set data.map_size to the stored size."
                )
            self.datasets[split] = crops
        return self.datasets[split]

    def _usable(self, split: str, names: list[str]) -> list[str]:
        """``names`` without the crops that ``t4m-data check`` finds problems in (counted in ``skipped``)."""
        problems = check_dataset(self.root)
        crop_file = [p.file.startswith((f"{CROPS_DIR}/", MAXH_PREFIX)) for p in problems]
        # whole-floor files (tours and floor ground truth) do not concern the crops
        floor_file = [p.file.startswith(WHOLE_FLOOR_DIRS) for p in problems]
        bad = {Path(p.file).stem for p, crop in zip(problems, crop_file, strict=True) if crop}
        shared = [
            p for p, crop, floor in zip(problems, crop_file, floor_file, strict=True) if not (crop or floor)
        ]
        if shared:
            raise DatasetFormatError(
                f"{self.root} has problems no crop can be skipped for: "
                + "; ".join(map(str, shared[:5]))
                + " (run `t4m-data check` for the full list)"
            )
        self.skipped[split] = [n for n in names if n in bad]
        if self.skipped[split]:
            details = "; ".join(str(p) for p in problems if Path(p.file).stem in self.skipped[split][:3])
            warnings.warn(
                f"data.skip_bad: skipping {len(self.skipped[split])} of {len(names)} '{split}' crops with "
                f"problems, e.g. {details}",
                stacklevel=2,
            )
        return [n for n in names if n not in bad]

    def setup(self, stage: str | None = None) -> None:
        wanted = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}
        splits = wanted.get(stage, ("train", "val"))
        if stage in ("test", "predict"):  # data without test crops is tested on other loaders (or floors)
            splits = tuple(split for split in splits if split in self.split_names())
        for split in splits:
            self.dataset(split)

    def use_features(self, split: str, entries: dict[str, Path]) -> None:
        """Serve stored egocentric features (``features`` (T, C, h, w) in place of ``rgb``) for ``split``'s
        loader from now on: ``entries`` maps every crop name to its file (see :mod:`t4m.data.features`)."""
        self.stored_features[split] = dict(entries)

    def loader(self, split: str, shuffle: bool = False) -> CropLoader:
        """A DataLoader over one split (over its stored features after :meth:`use_features`); ``shuffle``:
        the training order (:class:`EpochSampler`, sharded over the trainer's processes) and a stand-in for
        a batch whose crops were all skipped; else every crop once over the processes
        (:class:`ShardSampler`). Batches are pinned for a trainer on CUDA."""
        dataset = self.dataset(split)
        if split in self.stored_features:
            dataset = FeatureCrops(dataset, self.stored_features[split])
        if self.skip_bad:
            dataset = SkipUnreadable(dataset)
        trainer = self.trainer
        # per-pixel labels only for a pipeline that uses them (``needs_pixel_labels``), or without a trainer
        self.dataset(split).pixel_labels = trainer is None or getattr(
            trainer.lightning_module, "needs_pixel_labels", False
        )
        sampler: EpochSampler | ShardSampler = ShardSampler(dataset)
        if shuffle:
            replicas, rank = (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)
            sampler = EpochSampler(dataset, num_replicas=replicas, rank=rank, seed=run_seed())
        on_cuda = trainer is not None and trainer.strategy.root_device.type == "cuda"
        return CropLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=sampler,
            num_workers=self.num_workers,
            pin_memory=on_cuda,  # pinned batches are copied to the GPU without blocking
            persistent_workers=self.num_workers > 0,
            keep_empty=shuffle,
        )

    def train_dataloader(self) -> CropLoader:
        return self.loader("train", shuffle=True)

    def val_dataloader(self) -> CropLoader:
        return self.loader("val", shuffle=False)

    def test_dataloader(self) -> CropLoader:
        return self.loader("test", shuffle=False)

    def on_after_batch_transfer(
        self, batch: Batch | EmptyBatch | None, dataloader_idx: int
    ) -> Batch | EmptyBatch | None:
        """Photometric augmentation of training batches, on the device they were moved to."""
        trainer = self.trainer
        # batches of stored features (the two-stage pipeline) have no rgb left to augment; a batch whose
        # crops were all skipped (data.skip_bad) is None, or an EmptyBatch under DDP
        augmentable = isinstance(batch, dict) and "rgb" in batch
        if augmentable and self.augment is not None and trainer is not None and trainer.training:
            return augment_batch(self.augment, batch)
        return batch


class SyntheticWorldDataModule(CropsDataModule):
    """The embedded procedurally generated indoor world; built on first use, then read from disk.

    Args:
        preset: world preset name (``tiny``, ``paper``, ``tiny_pano``, ``tiny_narrow``, see
            :mod:`t4m.world.presets`); its camera must be ``camera``.
        num_train, num_val: crops generated per split.
        seed: world seed; the same seed gives the same bytes.
        Other arguments as :class:`CropsDataModule`.
    """

    def __init__(
        self,
        root: str | Path,
        preset: str = "tiny",
        num_train: int = 160,
        num_val: int = 32,
        seed: int = 0,
        **kwargs,
    ) -> None:
        super().__init__(root, **kwargs)
        from t4m.world import get_preset

        spec = get_preset(preset)
        if spec.camera != self.camera:
            raise ValueError(
                f"world preset {preset!r} renders {spec.camera} frames but data.camera is {self.camera!r}; "
                f"set data.camera={spec.camera} (the projector reads it)"
            )
        self.preset = preset
        self.sizes = {"train": num_train, "val": num_val}
        self.seed = seed

    def prepare_data(self) -> None:
        """Build the world into ``root`` unless it is complete; concurrent processes build it once."""
        from t4m.world import build_world_dataset, dataset_is_complete

        build_once(
            self.root,
            lambda: dataset_is_complete(self.root, self.preset, self.sizes),
            lambda: build_world_dataset(
                self.root, self.preset, sizes=self.sizes, seed=self.seed, progress=True
            ),
        )
