"""Depth error of a predicted depth map against the sensor's, over the pixels the sensor measured."""

from __future__ import annotations

import torch
from torch import Tensor
from torchmetrics import Metric

from t4m.geometry import check_shape

__all__ = ["DepthErrors"]


class DepthErrors(Metric):
    """Mean absolute error (metres) and mean absolute relative error of predicted depth, over every pixel
    with sensor depth > 0 of every frame seen (sums reduced over processes: DDP-exact).

    ``compute()`` returns ``{"depth_mae": metres, "depth_absrel": |d - d*| / d*}`` (NaN before any valid
    pixel).
    """

    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        for name in ("abs_sum", "rel_sum", "count"):
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: Tensor, target: Tensor) -> None:
        """Add frames: ``pred`` and ``target`` (..., H, W) z-depth in metres (target 0 = not measured)."""
        sizes = check_shape(target, ("...", "H", "W"), "target", hint="sensor depth in metres")
        if tuple(pred.shape) != tuple(target.shape):
            raise ValueError(
                f"pred depth {tuple(pred.shape)} must have the sensor depth's shape {tuple(target.shape)} "
                f"(H, W) = {(sizes['H'], sizes['W'])}"
            )
        valid = target > 0
        error = (pred.detach().double() - target.double()).abs()[valid]
        self.abs_sum += error.sum()
        self.rel_sum += (error / target.double()[valid]).sum()
        self.count += valid.sum()

    def compute(self) -> dict[str, Tensor]:
        # 0 / 0 = NaN before any valid pixel
        return {
            "depth_mae": (self.abs_sum / self.count).float(),
            "depth_absrel": (self.rel_sum / self.count).float(),
        }
