"""Lightning tasks of the paper's other mapping pipelines (Table 1 rows; Fig. 2 (a)-(c)).

Each is a :class:`~t4m.training.module.MapTask` around a module of :mod:`t4m.models.pipelines` (or a
Trans4Map with a frozen encoder), so the map metrics, checkpoints, ``t4m-train`` and ``t4m-eval`` (crops and
whole floors) are the same as for the one-stage :class:`~t4m.training.module.MapSegmentationTask`:

======================  ========================  ==============================================
config (``model=``)     task                      what trains
======================  ========================  ==============================================
``seg_gt_proj``         :class:`LabelProjectionTask`     nothing (the frames' ground truth, projected)
``seg_proj``            :class:`SegmenterTask`           an egocentric segmenter, on the frames' labels
``proj_seg``            :class:`TopDownSegmentationTask` a 2D network on projected RGB + height
``smnet``               :class:`OfflineFeatureTask`      memory + decoder, on stored frozen features
``trans4map``           ``MapSegmentationTask``          everything, end to end
======================  ========================  ==============================================

Hyper-parameters saved in checkpoints are plain values (modules and optimiser factories are left out), so
the checkpoints load with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.data.features import FEATURE_DTYPES, FeatureStore, state_digest
from t4m.geometry import MapProjector
from t4m.models.decoder import MapDecoder
from t4m.models.pipelines import LabelProjection, ProjectThenSegment, Segmenter, SegmentThenProject
from t4m.models.trans4map import Trans4Map, Trans4MapOutput
from t4m.training.module import FACTORIES, Batch, MapTask, check_modality
from t4m.training.offline import load_run_encoder, store_crop_features

__all__ = ["LabelProjectionTask", "OfflineFeatureTask", "SegmenterTask", "TopDownSegmentationTask"]

Optimizer = Callable[..., torch.optim.Optimizer]
Scheduler = Callable[..., torch.optim.lr_scheduler.LRScheduler]


def _frames_of(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    return batch["intrinsics"], batch["world_shift"]


class LabelProjectionTask(MapTask):
    """Seg. GT -> Proj. (Table 1's upper bound): the frames' ground-truth labels (``semantic``) projected by
    the max-height rule; nothing is learned, so ``t4m-train`` only validates and tests it.

    Args:
        projector: map size, resolution, ceiling margin.
        fusion: ``"winner"`` or ``"vote"`` (:mod:`t4m.models.pipelines.topdown`).
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        backbone, optimizer, scheduler: must be None. The config keeps the part slots of the learned
            pipelines (``model/backbone``, ``model/optim``) so that a table-wide override composes for every
            row; ``conf/model/seg_gt_proj.yaml`` empties them.
        scheduler_interval, class_balance: unused (kept with the optimiser slots).
    """

    needs_pixel_labels = True
    """The data module reads the frames' per-pixel labels for this pipeline (the others go without)."""

    def __init__(
        self,
        projector: MapProjector,
        fusion: str = "winner",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        backbone: Any = None,
        optimizer: Any = None,
        scheduler: Any = None,
        scheduler_interval: str = "epoch",
        class_balance: float = 0.0,
    ) -> None:
        for name, value in (("backbone", backbone), ("optimizer", optimizer), ("scheduler", scheduler)):
            if value is not None:
                raise ValueError(
                    f"seg_gt_proj learns nothing and takes no {name}; keep model.{name} null "
                    "(conf/model/seg_gt_proj.yaml)."
                )
        net = LabelProjection(projector, num_classes, fusion)
        super().__init__(net, None, None, scheduler_interval, num_classes, exclude_labels)
        self.save_hyperparameters(logger=False, ignore=["projector", "backbone", *FACTORIES])

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(batch, *_frames_of(batch))

    def _loss(self, batch: Batch) -> tuple[torch.Tensor | None, Trans4MapOutput]:
        return None, self(batch)


class SegmenterTask(MapTask):
    """Seg. -> Proj.: an egocentric segmenter (any backbone + per-pixel head) trained with cross-entropy on
    the frames' labels (``semantic``, every pixel); the map is its labels projected (``fusion``).

    Validation and test score the projected map like every pipeline; the logged loss is the per-pixel one.

    Args:
        backbone: egocentric encoder.
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.module.MapTask`.
        modality: ``"rgb"`` or ``"rgbd"``; must be the backbone's.
        fusion: ``"winner"`` (Seg. -> Proj.) or ``"vote"`` (label-histogram fusion).
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the class-weight exponent of the loss (see :class:`~t4m.training.module.MapTask`).
    """

    needs_pixel_labels = True
    """The data module reads the frames' per-pixel labels for this pipeline (the others go without)."""

    def __init__(
        self,
        backbone: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgb",
        fusion: str = "winner",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        check_modality(backbone, modality)
        net = SegmentThenProject(
            Segmenter(backbone, num_classes), LabelProjection(projector, num_classes, fusion)
        )
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(logger=False, ignore=["backbone", "projector", *FACTORIES])

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(batch, *_frames_of(batch))

    def pixel_loss(self, batch: Batch, logits: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of (B, T, C, H, W) logits against the frames' (B, T, H, W) labels."""
        if "semantic" not in batch:
            raise ValueError(
                "seg_proj trains on the frames' ground-truth labels, but the batch has no 'semantic': the "
                "crop files need a 'semantic' (T, H, W) dataset (the procedural world and t4m-data write it)."
            )
        return F.cross_entropy(
            logits.flatten(0, 1), batch["semantic"].flatten(0, 1).long(), weight=self.loss_weights()
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        return self.pixel_loss(batch, self.net.segment(batch))

    def _loss(self, batch: Batch) -> tuple[torch.Tensor, Trans4MapOutput]:
        logits = self.net.segment(batch)
        return self.pixel_loss(batch, logits), self.net.project(batch, logits, *_frames_of(batch))


class TopDownSegmentationTask(MapTask):
    """Proj. -> Seg.: each crop's frames projected into a top-down RGB (+ height) image by the max-height
    rule, then a 2D segmentation network (any backbone + per-pixel head) trained with the map loss.

    Args:
        backbone: the 2D network's encoder; RGB-D (``modality="rgbd"``) reads the height map as depth.
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.module.MapTask`.
        modality: ``"rgb"`` (image only) or ``"rgbd"`` (image + height); must be the backbone's.
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the class-weight exponent of the loss (see :class:`~t4m.training.module.MapTask`).
    """

    def __init__(
        self,
        backbone: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgbd",
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        check_modality(backbone, modality)
        net = ProjectThenSegment(Segmenter(backbone, num_classes), projector)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(logger=False, ignore=["backbone", "projector", *FACTORIES])

    def forward(self, batch: Batch) -> Trans4MapOutput:
        return self.net(batch, *_frames_of(batch))


class OfflineFeatureTask(MapTask):
    """SMNet's two-stage pipeline (Offline Project, Table 3's two-stage row): a frozen egocentric encoder
    writes the features of every frame once to disk; the memory and the decoder train on them.

    At the start of fitting, every train and val crop file is encoded (all its frames) into a
    :class:`~t4m.data.features.FeatureStore` under ``feature_cache``, keyed by the encoder weights' digest and
    the frame file's content, so a later run with the same encoder writes nothing; the data module then
    serves ``features`` instead of ``rgb`` (:meth:`~t4m.data.datamodule.CropsDataModule.use_features`).
    Batches with ``rgb`` (map snapshots, ``t4m-eval``, whole floors) are encoded online by the same frozen
    encoder, which gives the same features.

    Args:
        backbone: the egocentric encoder, frozen (SMNet: RedNet, RGB-D); its weights come from
            ``model.backbone.pretrained`` (a weight file) or ``encoder_from``.
        memory: allocentric memory (SMNet: one forward GRU).
        projector: map size, resolution, ceiling margin.
        optimizer, scheduler, scheduler_interval: as :class:`~t4m.training.module.MapTask` (only the memory
            and the decoder are trained).
        modality: must be the backbone's.
        feature_cache: the store's folder.
        feature_dtype: ``"float32"`` or ``"float16"`` on disk.
        encoder_from: a finished t4m run's checkpoint whose encoder becomes the frozen one (a ``seg_proj``
            run's segmenter, a ``trans4map`` run), or None.
        decoder: map decoder (default: the published one).
        num_classes: labels.
        exclude_labels: labels left out of the metric means.
        class_balance: the map loss's class-weight exponent (see :class:`~t4m.training.module.MapTask`).
        chunk_frames: frames encoded at a time while storing.
    """

    def __init__(
        self,
        backbone: nn.Module,
        memory: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgbd",
        feature_cache: str = "cache/features",
        feature_dtype: str = "float32",
        encoder_from: str | None = None,
        decoder: nn.Module | None = None,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
        chunk_frames: int = 8,
    ) -> None:
        check_modality(backbone, modality)
        if feature_dtype not in FEATURE_DTYPES:
            raise ValueError(f"model.feature_dtype must be one of {FEATURE_DTYPES}, got {feature_dtype!r}.")
        if encoder_from is not None:
            load_run_encoder(backbone, encoder_from)
        backbone.requires_grad_(False)
        feature_cache = str(feature_cache)
        decoder = decoder if decoder is not None else MapDecoder(memory.out_channels, num_classes)
        net = Trans4Map(encoder=backbone, memory=memory, decoder=decoder, projector=projector)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.save_hyperparameters(
            logger=False, ignore=["backbone", "memory", "projector", "decoder", *FACTORIES]
        )
        self.store: FeatureStore | None = None
        self._report: dict[str, float] = {}
        self.net.encoder.eval()

    def train(self, mode: bool = True) -> OfflineFeatureTask:
        """As ``nn.Module.train``, but the frozen encoder stays in eval mode (batch-norm statistics too)."""
        super().train(mode)
        self.net.encoder.eval()
        return self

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
        stats = self.store.stats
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
        ``offline_bytes_written`` (0 when everything was reused), ``offline_files_written`` / ``_reused``."""
        return dict(self._report) or super().resource_report()
