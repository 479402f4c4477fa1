"""Photometric augmentation of frame sequences, applied to whole batches on the device (kornia).

Only pixel values change (colour jitter, Gaussian blur, Gaussian noise): depth, poses and the map geometry
stay as they are, so the projection of every pixel and the ground truth remain valid. The data modules
apply it in ``on_after_batch_transfer`` while training, never to validation or test batches.

Config (``data.augment``; a sub-entry set to ``null`` turns that operation off)::

    augment:
      enabled: true
      same_on_sequence: true   # one colour/blur draw per crop, shared by its T frames
      color_jitter: {p: 0.8, brightness: 0.25, contrast: 0.25, saturation: 0.25, hue: 0.02}
      blur: {p: 0.2, kernel_size: 5, sigma: [0.1, 1.2]}
      noise: {p: 0.2, std: 0.02}   # in [0, 1] intensity units, drawn per frame
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import kornia.augmentation as K
import torch
from torch import Tensor, nn

from t4m.geometry import check_shape
from t4m.layout import Batch

__all__ = ["DEFAULT_AUGMENT", "PhotometricAugment", "augment_batch", "build_augment"]

DEFAULT_AUGMENT: dict[str, Any] = {
    "same_on_sequence": True,
    "color_jitter": {"p": 0.8, "brightness": 0.25, "contrast": 0.25, "saturation": 0.25, "hue": 0.02},
    "blur": {"p": 0.2, "kernel_size": 5, "sigma": (0.1, 1.2)},
    "noise": {"p": 0.2, "std": 0.02},
}
"""The operations and strengths used when ``data.augment`` only says ``enabled: true``."""

_KEYS = {"enabled", "same_on_sequence", "color_jitter", "blur", "noise"}


class PhotometricAugment(nn.Module):
    """Random colour jitter, Gaussian blur and Gaussian noise of RGB frame sequences.

    Args:
        color_jitter: kornia ``ColorJitter`` arguments (``p``, ``brightness``, ``contrast``, ``saturation``,
            ``hue``) or None for none.
        blur: kornia ``RandomGaussianBlur`` arguments (``p``, ``kernel_size``, ``sigma`` (min, max) pixels)
            or None.
        noise: ``p`` and ``std`` (in [0, 1] intensity units) of additive Gaussian noise, or None.
        same_on_sequence: draw the jitter and blur once per sample and apply them to all its frames (one
            camera's exposure); False draws them per frame.

    ``forward(rgb)``: rgb (B, T, 3, H, W) uint8 (or float in [0, 255]) -> the same shape and dtype.
    """

    def __init__(
        self,
        color_jitter: Mapping[str, Any] | None = None,
        blur: Mapping[str, Any] | None = None,
        noise: Mapping[str, Any] | None = None,
        same_on_sequence: bool = True,
    ) -> None:
        super().__init__()
        ops: list[nn.Module] = []
        if color_jitter:
            ops.append(K.ColorJitter(**_args(color_jitter, "color_jitter")))
        if blur:
            kwargs = _args(blur, "blur")
            kwargs["sigma"] = tuple(kwargs.get("sigma", (0.1, 1.2)))
            kwargs.setdefault("kernel_size", 5)
            ops.append(K.RandomGaussianBlur(**kwargs))
        self.sequence = (
            K.VideoSequential(*ops, data_format="BTCHW", same_on_frame=bool(same_on_sequence))
            if ops
            else None
        )
        self.noise = K.RandomGaussianNoise(mean=0.0, **_args(noise, "noise")) if noise else None

    def forward(self, rgb: Tensor) -> Tensor:
        check_shape(rgb, ("B", "T", 3, "H", "W"), "rgb", hint="a batch of RGB frame sequences")
        if self.sequence is None and self.noise is None:
            return rgb
        images = rgb.float() / 255.0
        if self.sequence is not None:
            images = self.sequence(images)
        if self.noise is not None:
            images = self.noise(images.flatten(0, 1)).view_as(images)
        images = images.clamp(0.0, 1.0) * 255.0
        return images.round().to(rgb.dtype) if not rgb.is_floating_point() else images.to(rgb.dtype)


def _args(config: Mapping[str, Any], name: str) -> dict[str, Any]:
    if not isinstance(config, Mapping):
        raise TypeError(f"data.augment.{name} must be a mapping of arguments or null, got {config!r}")
    return dict(config)


def build_augment(config: Mapping[str, Any] | None) -> PhotometricAugment | None:
    """The augmentation of a ``data.augment`` config, or None when it is absent or ``enabled`` is false.

    Keys: ``enabled`` (default true when the mapping is given), ``same_on_sequence``, ``color_jitter``,
    ``blur``, ``noise`` (missing keys take :data:`DEFAULT_AUGMENT`; ``null`` turns an operation off).
    """
    if config is None:
        return None
    if not isinstance(config, Mapping):
        raise TypeError(f"data.augment must be a mapping (or null), got {config!r}")
    unknown = set(config) - _KEYS
    if unknown:
        raise ValueError(f"data.augment has unknown keys {sorted(unknown)}; known keys are {sorted(_KEYS)}")
    if not config.get("enabled", True):
        return None
    merged = {**DEFAULT_AUGMENT, **{k: v for k, v in config.items() if k != "enabled"}}
    return PhotometricAugment(
        color_jitter=merged["color_jitter"],
        blur=merged["blur"],
        noise=merged["noise"],
        same_on_sequence=bool(merged["same_on_sequence"]),
    )


@torch.no_grad()
def augment_batch(augment: PhotometricAugment | None, batch: Batch) -> Batch:
    """``batch`` with its ``rgb`` augmented (a new dict; the other entries are shared)."""
    if augment is None:
        return batch
    return Batch(**{**batch, "rgb": augment(batch["rgb"])})
