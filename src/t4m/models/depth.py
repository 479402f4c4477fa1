"""Depth heads: metric depth predicted from the encoder's egocentric features, for mapping without a depth
sensor (``model.depth=predicted``).

A head maps features ``(N, C, h, w)`` to depth ``(N, h, w)`` in metres, ``max_depth * sigmoid(x)`` (so
always in (0, max_depth): every pixel projects), then upsamples it bilinearly (``align_corners=True``, the
rule the memory's reads use) to the image's ``(H, W)``: one channel, so the full-size map is cheap. Heads
are looked up by name (``build_depth_head("conv", in_channels=64)``); a new one is registered with
:func:`register_depth_head` and tested with the others.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch.nn.functional as F
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HABITAT_MAX_DEPTH
from t4m.geometry import check_shape
from t4m.models.registry import Registry

__all__ = ["DEPTH_HEADS", "DepthHead", "build_depth_head", "list_depth_heads", "register_depth_head"]

INITIAL_DEPTH: float = 2.5
"""Metres every pixel's depth starts at (the last layer's bias): a typical indoor distance."""

_REGISTRY = Registry("depth head")
DEPTH_HEADS = _REGISTRY.classes
"""Registered depth head classes by name."""
register_depth_head = _REGISTRY.register
"""Class decorator adding a depth head to :data:`DEPTH_HEADS` under a name."""
list_depth_heads = _REGISTRY.names
"""Names of all registered depth heads, sorted."""
build_depth_head = _REGISTRY.build
"""``build_depth_head(name, in_channels=..., **cfg)``: the depth head registered as ``name``."""


class DepthHead(nn.Module):
    """Base class: :meth:`layers` give one logit per feature pixel, turned into metres and upsampled.

    Args:
        in_channels: channels C of the egocentric features.
        max_depth: metres, the largest depth predicted (Habitat's sensor range by default).
    """

    def __init__(self, in_channels: int = EGO_CHANNELS, max_depth: float = HABITAT_MAX_DEPTH) -> None:
        super().__init__()
        if in_channels < 1 or not max_depth > INITIAL_DEPTH:
            raise ValueError(
                f"in_channels must be >= 1 and max_depth > {INITIAL_DEPTH} m, got {in_channels}, {max_depth}"
            )
        self.in_channels = in_channels
        self.max_depth = float(max_depth)
        self.net = self.layers(in_channels)
        last = self.net[-1] if isinstance(self.net, nn.Sequential) else self.net
        nn.init.constant_(last.bias, math.log(INITIAL_DEPTH / (self.max_depth - INITIAL_DEPTH)))

    def layers(self, in_channels: int) -> nn.Module:
        """Features (N, C, h, w) -> logits (N, 1, h, w); the last module has the bias set to
        :data:`INITIAL_DEPTH`."""
        raise NotImplementedError

    def forward(self, features: Tensor, image_size: Sequence[int]) -> Tensor:
        """Depth of every image pixel.

        Args:
            features: (N, C, h, w) egocentric features.
            image_size: (H, W) of the images, in pixels.

        Returns:
            (N, H, W) z-depth in metres, in (0, max_depth).
        """
        check_shape(features, ("N", self.in_channels, "h", "w"), "features", hint="egocentric features")
        depth = self.max_depth * self.net(features).sigmoid()
        size = (int(image_size[0]), int(image_size[1]))
        return F.interpolate(depth, size=size, mode="bilinear", align_corners=True)[:, 0]

    def extra_repr(self) -> str:
        return f"in_channels={self.in_channels}, max_depth={self.max_depth}"


@register_depth_head("conv")
class ConvDepthHead(DepthHead):
    """Two 3 x 3 convolutions (batch norm, ReLU) and a 1 x 1 one: a light head that sees each pixel's
    neighbourhood."""

    def layers(self, in_channels: int) -> nn.Module:
        hidden = max(in_channels // 2, 1)
        return nn.Sequential(
            nn.Conv2d(in_channels, in_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(in_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(in_channels, hidden, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 1, 1),
        )


@register_depth_head("linear")
class LinearDepthHead(DepthHead):
    """One 1 x 1 convolution: depth as a linear read-out of each pixel's feature (a probe)."""

    def layers(self, in_channels: int) -> nn.Module:
        return nn.Conv2d(in_channels, 1, 1)
