"""The task of ``model=smnet``: SMNet's two-stage pipeline, a frozen encoder's features stored once, the
memory and the decoder trained on them (the paper's Fig. 2 (c), Table 3's two-stage row)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.data.features import FEATURE_DTYPES, FeatureStore, StoreStats, state_digest
from t4m.geometry import MapProjector
from t4m.layout import Batch
from t4m.models.baselines import SMNet
from t4m.models.trans4map import Trans4MapOutput
from t4m.ranks import gather_from_ranks
from t4m.training.offline import load_run_encoder, store_crop_features
from t4m.training.tasks.base import (
    FACTORIES,
    MapTask,
    Optimizer,
    Scheduler,
    build_decoder,
    check_modality,
)

__all__ = ["SMNetTask"]


class SMNetTask(MapTask):
    """SMNet's two-stage pipeline (Offline Project, Table 3's two-stage row): the frozen egocentric encoder
    of an :class:`~t4m.models.baselines.SMNet` writes the features of every frame once to disk; the memory
    and the decoder train on them.

    At the start of fitting, every train and val crop file is encoded (all its frames) into a
    :class:`~t4m.data.features.FeatureStore` under ``feature_cache``, keyed by the encoder weights' digest and
    the frame file's content, so a later run with the same encoder writes nothing; the data module then
    serves ``features`` instead of ``rgb`` (:meth:`~t4m.data.datamodule.CropsDataModule.use_features`).
    Batches with ``rgb`` (map snapshots, ``t4m-eval``, whole floors) are encoded online by the same frozen
    encoder, which gives the same features.

    Args:
        encoder: the egocentric encoder, frozen (SMNet: RedNet, RGB-D); its weights come from
            ``model.encoder.pretrained`` (a weight file) or ``encoder_from``.
        memory: allocentric memory (SMNet: one forward GRU).
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.tasks.base.MapTask` (only the
            memory and the decoder are trained).
        modality: must be the encoder's.
        feature_cache: the store's folder.
        feature_dtype: ``"float32"`` or ``"float16"`` on disk.
        encoder_from: a finished t4m run's checkpoint whose encoder becomes the frozen one (a ``seg_proj``
            run's segmenter, a ``trans4map`` run), or None.
        decoder: map decoder factory taking ``in_channels`` (``model/decoder``); None: the published one.
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the map loss's class-weight exponent (see :class:`~t4m.training.tasks.base.MapTask`).
        chunk_frames: frames encoded at a time while storing.
    """

    def __init__(
        self,
        encoder: nn.Module,
        memory: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgbd",
        feature_cache: str = "cache/features",
        feature_dtype: str = "float32",
        encoder_from: str | None = None,
        decoder: Callable[..., nn.Module] | None = None,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
        chunk_frames: int = 8,
    ) -> None:
        check_modality(encoder, modality)
        if feature_dtype not in FEATURE_DTYPES:
            raise ValueError(f"model.feature_dtype must be one of {FEATURE_DTYPES}, got {feature_dtype!r}.")
        if encoder_from is not None:
            load_run_encoder(encoder, encoder_from)
        feature_cache = str(feature_cache)
        decoder = build_decoder(decoder, memory, num_classes)
        net = SMNet(encoder=encoder, memory=memory, decoder=decoder, projector=projector)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(
            logger=False, ignore=["encoder", "memory", "projector", "decoder", *FACTORIES]
        )
        self.store: FeatureStore | None = None
        self._report: dict[str, float] = {}

    def forward(self, batch: Batch) -> Trans4MapOutput:
        if "features" not in batch:
            return super().forward(batch)
        return self.net.map_features(
            batch["features"],
            batch["depth"],
            batch["pose"],
            batch["intrinsics"],
            batch["world_shift"],
            indices=batch.get("indices"),
        )

    def on_fit_start(self) -> None:
        """Stage one: store the train and val crops' features (reusing stored ones), then serve them."""
        datamodule = self.trainer.datamodule
        if not callable(getattr(datamodule, "use_features", None)):
            raise TypeError(
                f"model=smnet trains on stored features, which {type(datamodule).__name__} cannot serve; use "
                "a crop data module (data=mp3d, mp3d_fixture, synthetic_*)."
            )
        hp = self.hparams
        self.store = FeatureStore(
            hp.feature_cache, state_digest(self.net.encoder.state_dict()), hp.feature_dtype
        )
        strategy = self.trainer.strategy
        files, split_entries = [], {}
        for split in ("train", "val"):
            crops = datamodule.dataset(split)
            split_entries[split] = store_crop_features(
                self.net, crops, self.store, self.global_rank, self.trainer.world_size, hp.chunk_frames
            )
            files += [crops.crop_path(name) for name in crops.names]
        strategy.barrier("t4m-offline-features")
        if self.trainer.is_global_zero:
            self.store.save_memo()
        for split, entries in split_entries.items():
            datamodule.use_features(split, entries)
        stats = StoreStats.combined(gather_from_ranks(self.store.stats))  # every process's share
        self._report = {
            "storage_bytes": float(self.store.bytes_on_disk(files)),
            "storage_frames": float(self.store.frames_on_disk(files)),
            "offline_seconds": stats.seconds,
            "offline_bytes_written": float(stats.bytes_written),
            "offline_files_written": float(stats.files_written),
            "offline_files_reused": float(stats.files_reused),
        }

    def resource_report(self) -> dict[str, float]:
        """The store's figures after :meth:`on_fit_start`: ``storage_bytes`` (bytes on disk of the features
        this run's crops need), ``storage_frames``, ``offline_seconds`` (hashing + encoding + writing),
        ``offline_bytes_written`` (0 when everything was reused), ``offline_files_written`` / ``_reused``;
        under DDP over all processes (seconds: the slowest's)."""
        return dict(self._report) or super().resource_report()
