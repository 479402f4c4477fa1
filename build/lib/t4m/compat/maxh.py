"""SMNet's maxH indices (into a frame's inlier pixels) <-> t4m's flat pixel indices (over all pixels).

The published ``smnet_training_data_maxHIndices_*`` files give, per frame and map cell, the index of the
winning pixel among the frame's inlier pixels (``masks_outliers`` False), counted in row-major order,
or -1. t4m's :class:`~t4m.models.trans4map.Trans4Map` and memories take the flat pixel index
``v * W + u`` over all pixels instead.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["pixels_to_published_indices", "published_indices_to_pixels"]


def _check(indices: Tensor, masks_outliers: Tensor, name: str) -> None:
    if masks_outliers.dtype != torch.bool:
        raise TypeError(f"masks_outliers must be a bool tensor (True = outlier), got {masks_outliers.dtype}")
    if indices.ndim < 2 or masks_outliers.ndim != indices.ndim + 1:
        raise ValueError(
            f"{name} (..., T, N) and masks_outliers (..., T, H, W) must share their leading dims, got "
            f"{tuple(indices.shape)} and {tuple(masks_outliers.shape)}"
        )
    if indices.shape[:-1] != masks_outliers.shape[:-2]:
        raise ValueError(
            f"{name} {tuple(indices.shape)} and masks_outliers {tuple(masks_outliers.shape)} disagree on "
            f"(..., T): {tuple(indices.shape[:-1])} vs {tuple(masks_outliers.shape[:-2])}"
        )
    if indices.is_floating_point() or indices.dtype == torch.bool:
        raise TypeError(f"{name} must be an integer tensor, got {indices.dtype}")


def published_indices_to_pixels(indices: Tensor, masks_outliers: Tensor) -> Tensor:
    """Inlier-pixel indices (published maxH files) -> flat pixel indices ``v * W + u``.

    Args:
        indices: (..., T, N) integer, the k-th inlier pixel of the frame (row-major), or -1 for none;
            N = Hm * Wm cells.
        masks_outliers: (..., T, H, W) bool, True where a pixel is an outlier.

    Returns:
        (..., T, N) long: flat pixel index over all H * W pixels, -1 where ``indices`` is negative.

    Raises:
        ValueError: shapes disagree, or an index is not below its frame's inlier count.
        TypeError: non-integer indices or a non-bool mask.
    """
    _check(indices, masks_outliers, "indices")
    inlier = ~masks_outliers.flatten(-2)
    counts = inlier.sum(-1, keepdim=True)
    indices = indices.long()
    if bool((indices >= counts).any()):
        raise ValueError(
            "an index is beyond the number of inlier pixels of its frame: indices and masks_outliers must "
            f"come from the same crop (largest index {int(indices.max())}, "
            f"fewest inliers {int(counts.min())})"
        )
    # stable sort puts the inlier positions first, in increasing (row-major) order
    order = torch.argsort((~inlier).to(torch.uint8), dim=-1, stable=True)
    pixels = order.gather(-1, indices.clamp_min(0))
    return torch.where(indices < 0, torch.full_like(pixels, -1), pixels)


def pixels_to_published_indices(pixels: Tensor, masks_outliers: Tensor) -> Tensor:
    """Flat pixel indices ``v * W + u`` -> inlier-pixel indices (the inverse of the above).

    Args:
        pixels: (..., T, N) integer flat pixel index per cell, -1 for none.
        masks_outliers: (..., T, H, W) bool, True where a pixel is an outlier.

    Returns:
        (..., T, N) long: rank of the pixel among its frame's inliers (row-major), -1 where ``pixels`` is.

    Raises:
        ValueError: shapes disagree, a pixel is outside the frame, or a pixel is an outlier.
        TypeError: non-integer pixels or a non-bool mask.
    """
    _check(pixels, masks_outliers, "pixels")
    inlier = ~masks_outliers.flatten(-2)
    pixels = pixels.long()
    if bool((pixels >= inlier.shape[-1]).any()):
        raise ValueError(f"a pixel index is beyond the frame's {inlier.shape[-1]} pixels")
    safe = pixels.clamp_min(0)
    valid = pixels >= 0
    if bool((valid & ~inlier.gather(-1, safe)).any()):
        raise ValueError(
            "a pixel index points at an outlier pixel (masks_outliers True): it has no inlier rank"
        )
    rank = inlier.long().cumsum(-1) - 1
    return torch.where(valid, rank.gather(-1, safe), torch.full_like(safe, -1))
