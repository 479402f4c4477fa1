"""The task of ``model=trans4map``: the one-stage Trans4Map trained end to end (the paper's Fig. 2 (d))."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from torch import nn

from t4m.constants import NUM_CLASSES
from t4m.geometry import MapProjector
from t4m.models.trans4map import Trans4Map
from t4m.training.tasks.base import FACTORIES, MapTask, Optimizer, Scheduler, build_decoder, check_modality

__all__ = ["Trans4MapTask"]


class Trans4MapTask(MapTask):
    """Egocentric frames in, allocentric semantic map out: the one-stage Trans4Map trained end to end.

    The parts are built by Hydra from ``model/encoder``, ``model/memory`` and friends and composed
    here into a :class:`~t4m.models.trans4map.Trans4Map`.

    Args:
        encoder: egocentric encoder, (N, 3, H, W) -> (N, 64, H/4, W/4).
        memory: allocentric memory (see :mod:`t4m.models.memory`).
        projector: depth + pose -> map cells (see :class:`~t4m.geometry.MapProjector`).
        optimizer: partial optimiser taking the parameters.
        scheduler: partial LR scheduler taking the optimiser, or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps. A per-step scheduler is
            also given ``total_steps``, the run's number of optimiser steps.
        modality: ``"rgb"`` or ``"rgbd"`` (``model.modality``); must be the encoder's modality.
        decoder: map decoder factory taking ``in_channels`` (``model/decoder``); None: the published one.
        num_classes: labels predicted.
        exclude_labels: labels left out of the metric means (Replica: fireplace).
        class_balance: the map loss's class-weight exponent (see :class:`~t4m.training.tasks.base.MapTask`).
    """

    def __init__(
        self,
        encoder: nn.Module,
        memory: nn.Module,
        projector: MapProjector,
        optimizer: Optimizer,
        scheduler: Scheduler | None = None,
        scheduler_interval: str = "epoch",
        modality: str = "rgb",
        decoder: Callable[..., nn.Module] | None = None,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_balance: float = 0.0,
    ) -> None:
        check_modality(encoder, modality)
        decoder = build_decoder(decoder, memory, num_classes)
        net = Trans4Map(encoder=encoder, memory=memory, decoder=decoder, projector=projector)
        super().__init__(
            net, optimizer, scheduler, scheduler_interval, num_classes, exclude_labels, class_balance
        )
        parts = ["encoder", "memory", "projector", "decoder"]
        self.save_hyperparameters(logger=False, ignore=[*parts, *FACTORIES])
