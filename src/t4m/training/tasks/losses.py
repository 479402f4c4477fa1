"""The losses the mapping tasks share: the map cross-entropy on observed cells, its class weights, the depth
head's L1 loss, and the zero loss of a DDP step without crops."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["balanced_class_weights", "depth_l1", "observed_cross_entropy", "zero_loss"]


def observed_cross_entropy(
    logits: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    class_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Cross-entropy averaged over the cells where ``mask`` holds.

    Args:
        logits: (B, C, Hm, Wm) class scores.
        target: (B, Hm, Wm) labels.
        mask: (B, Hm, Wm) bool, the observed cells.
        class_weights: (C,) weight of each label's cells, or ``None`` (all 1); the mean is then weighted,
            as ``F.cross_entropy(weight=...)`` weighs it.

    Returns:
        Scalar loss; zero (with a gradient path) when no cell is observed.
    """
    loss = F.cross_entropy(logits, target, reduction="none")
    weight = mask.to(loss.dtype)
    if class_weights is not None:
        weight = weight * class_weights.to(loss.dtype)[target]
    return (loss * weight).sum() / weight.sum().clamp_min(torch.finfo(loss.dtype).tiny)


def depth_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean absolute error in metres of predicted depth ``pred`` against ``target`` (both (..., H, W)) over
    the pixels where ``target > 0``; zero (with a gradient path) where there are none."""
    valid = (target > 0).to(pred.dtype)
    return ((pred - target.to(pred.dtype)).abs() * valid).sum() / valid.sum().clamp_min(1)


def zero_loss(module: nn.Module) -> torch.Tensor:
    """0 times the sum of ``module``'s trainable parameters: a zero loss whose gradient is zero (not None)
    for every one of them, the step of a DDP process without crops (:class:`~t4m.data.loading.EmptyBatch`)."""
    return sum(p.sum() for p in module.parameters() if p.requires_grad) * 0.0


def balanced_class_weights(counts: torch.Tensor, power: float) -> torch.Tensor:
    """Class weights ``w_c ~ f_c ** -power`` from label counts, scaled so that the cells' mean weight is 1.

    Args:
        counts: (C,) how often each label occurs.
        power: 0 gives all ones, 1 inverse-frequency weights.

    Returns:
        (C,) float32 weights; a label that never occurs gets weight 1 (it has no cell to weigh).
    """
    freq = counts.double() / counts.sum().clamp_min(1)
    present = freq > 0
    weights = torch.where(present, freq, 1.0) ** -power  # absent labels: 1, and 0 cells in the mean below
    scale = (freq * weights).sum().clamp_min(torch.finfo(freq.dtype).tiny)  # 0 only when nothing is present
    return torch.where(present, weights / scale, 1.0).float()
