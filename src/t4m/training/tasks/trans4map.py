"""The task of ``model=trans4map``: the one-stage Trans4Map trained end to end (the paper's Fig. 2 (d))."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.data.loading import EmptyBatch
from t4m.geometry import SoftProjector
from t4m.layout import Batch
from t4m.metrics import DepthErrors
from t4m.models.trans4map import Projector, Trans4Map, Trans4MapOutput
from t4m.training.tasks.base import FACTORIES, MapTask, Optimizer, Scheduler, build_decoder, check_modality
from t4m.training.tasks.losses import depth_l1

__all__ = ["Trans4MapTask"]


class Trans4MapTask(MapTask):
    """Egocentric frames in, allocentric semantic map out: the one-stage Trans4Map trained end to end.

    The parts are built by Hydra from ``model/encoder``, ``model/memory`` and friends and composed
    here into a :class:`~t4m.models.trans4map.Trans4Map`.

    Args:
        encoder: egocentric encoder, (N, 3, H, W) -> (N, 64, H/4, W/4).
        memory: allocentric memory (see :mod:`t4m.models.memory`).
        projector: depth + pose -> map cells (``model/projector``: :class:`~t4m.geometry.MapProjector`, the
            paper's, or :class:`~t4m.geometry.SoftProjector`, differentiable).
        optimizer: partial optimiser taking the parameters.
        scheduler: partial LR scheduler taking the optimiser, or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps. A per-step scheduler is
            also given ``total_steps``, the run's number of optimiser steps.
        modality: ``"rgb"`` or ``"rgbd"`` (``model.modality``); must be the encoder's modality.
        decoder: map decoder factory taking ``in_channels`` (``model/decoder``); None: the published one.
        num_classes: labels predicted.
        exclude_labels: labels left out of the metric means (Replica: fireplace).
        class_balance: the map loss's class-weight exponent (see :class:`~t4m.training.tasks.base.MapTask`).
        depth: ``"sensor"`` maps with the batch's depth; ``"predicted"`` with the depth a depth head
            predicts from the encoder's features (RGB alone at test time), the batch's depth supervising it.
        depth_head: depth head factory taking ``in_channels`` (``model.depth_head``); used with
            ``depth="predicted"`` only.
        depth_loss: weight of the depth head's L1 loss on pixels with depth > 0, added to the map loss;
            0 trains it through the map loss alone.
    """

    def __init__(
        self,
        encoder: nn.Module,
        memory: nn.Module,
        projector: Projector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgb",
        decoder: Callable[..., nn.Module] | None = None,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
        depth: str = "sensor",
        depth_head: Callable[..., nn.Module] | None = None,
        depth_loss: float = 1.0,
    ) -> None:
        check_modality(encoder, modality)
        if depth not in ("sensor", "predicted"):
            raise ValueError(f"model.depth must be 'sensor' or 'predicted', got {depth!r}")
        if not depth_loss >= 0:
            raise ValueError(
                f"model.depth_loss must be a weight >= 0 (0: the map loss alone), got {depth_loss!r}"
            )
        if depth == "predicted" and depth_head is None:
            raise ValueError(
                "model.depth=predicted needs a depth head: set model.depth_head (t4m.models.depth)"
            )
        if depth == "predicted" and depth_loss == 0 and not isinstance(projector, SoftProjector):
            raise ValueError(
                "model.depth=predicted with model/projector=maxh and model.depth_loss=0 trains nothing of "
                "the depth head (no gradient crosses the max-height winners): use model/projector=soft, or "
                "a model.depth_loss > 0"
            )
        head = depth_head(in_channels=memory.in_channels) if depth == "predicted" else None
        decoder = build_decoder(decoder, memory, num_classes)
        net = Trans4Map(encoder=encoder, memory=memory, decoder=decoder, projector=projector, depth_head=head)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        self.depth_loss = float(depth_loss)
        self.val_depth = DepthErrors()
        self.test_depth = DepthErrors()
        parts = ["encoder", "memory", "projector", "decoder", "depth_head"]
        self.save_hyperparameters(logger=False, ignore=[*parts, *FACTORIES])

    @property
    def predicts_depth(self) -> bool:
        """Whether the map is built from predicted depth (``model.depth=predicted``)."""
        return self.net.depth_head is not None

    def _loss(self, batch: Batch) -> tuple[torch.Tensor | None, Trans4MapOutput]:
        """The map loss, plus ``depth_loss`` x the depth head's L1 error where the batch has depth."""
        loss, out = super()._loss(batch)
        if out.depth is not None and self.depth_loss > 0:
            loss = loss + self.depth_loss * depth_l1(out.depth, batch["depth"])
        return loss, out

    def validation_step(self, batch: Batch | EmptyBatch, batch_idx: int) -> None:
        self._update_depth(batch, self._eval_step(batch, self.val_metrics, self.val_loss), self.val_depth)

    def test_step(self, batch: Batch | EmptyBatch, batch_idx: int) -> None:
        self._update_depth(batch, self._eval_step(batch, self.test_metrics, self.test_loss), self.test_depth)

    def _update_depth(
        self, batch: Batch | EmptyBatch, out: Trans4MapOutput | None, errors: DepthErrors
    ) -> None:
        if out is not None and out.depth is not None:
            errors.update(out.depth, batch["depth"])

    def _log_depth(self, stage: str, errors: DepthErrors) -> None:
        # every process logs (compute() reduces over all of them), also one whose crops were all unreadable
        if self.predicts_depth:
            results = errors.compute()
            self.last_results.setdefault(stage, {}).update({k: v.detach().cpu() for k, v in results.items()})
            self.log_dict({f"{stage}/{k}": v for k, v in results.items()}, sync_dist=True)
        errors.reset()

    def on_validation_epoch_end(self) -> None:
        super().on_validation_epoch_end()
        self._log_depth("val", self.val_depth)

    def on_test_epoch_end(self) -> None:
        super().on_test_epoch_end()
        self._log_depth("test", self.test_depth)
