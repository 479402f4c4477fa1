"""SegFormer's all-MLP decode head, as used by Trans4Map to turn a 4-level pyramid into 1/4-scale features.

Two fusion variants, both with the published module names so that existing files load unchanged:

- ``fuse="trans4map"`` (default; Trans4Map's published ``Backbone/segformer.py``): the concatenated
  projections go through ``linear_fuse`` = Conv2d(L * embed_dim, out_channels, 1) with bias, and that is the
  output. (The published model also holds a ``linear_pred`` Conv2d(64, 13, 1) whose result it never uses;
  t4m leaves it out, so loading a published checkpoint drops the ``linear_pred.*`` keys.)
- ``fuse="segformer"`` (SegFormer's mmseg decode head): ``linear_fuse`` = 1x1 conv without bias
  (``linear_fuse.conv``), BatchNorm (``linear_fuse.bn``), ReLU to embed_dim, then ``linear_pred`` =
  Conv2d(embed_dim, out_channels, 1), the key names of SegFormer's ``decode_head.*``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["FUSE_MODES", "SegFormerHead"]

FUSE_MODES: tuple[str, ...] = ("trans4map", "segformer")


class LinearEmbed(nn.Module):
    """The published ``linear_c{i}``: a per-pixel Linear ``proj`` C_in -> D, which :class:`SegFormerHead`
    applies folded into its fusion (so it has no forward of its own)."""

    def __init__(self, in_channels: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(in_channels, embed_dim)


class ConvBNReLU(nn.Module):
    """1x1 conv (no bias) ``conv`` -> BatchNorm ``bn`` -> ReLU: (N, C_in, h, w) -> (N, C_out, h, w).

    The names follow mmcv's ConvModule, which SegFormer's ``linear_fuse`` is.
    """

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size=1, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class SegFormerHead(nn.Module):
    """All-MLP head: project every level to ``embed_dim``, upsample to level 1, concatenate, fuse.

    Args:
        in_channels: channels C_1..C_L of the input levels, finest (level 1, e.g. stride 4) first.
        embed_dim: width D of the per-level projections ``linear_c1`` .. ``linear_cL`` (each a ``.proj``
            Linear(C_i, D)).
        out_channels: output channels (64 in Trans4Map).
        fuse: "trans4map" or "segformer", see the module docstring.

    Forward:
        features: L maps, level i of shape (N, C_i, h_i, w_i), level 1 the largest (any memory layout).
        size: output (h, w); default (h_1, w_1). Single-scale backbones (FAN, all levels at 1/16) pass 1/4
            of the image size here.
        returns: (N, out_channels, h, w). Each level whose size differs from (h, w) is resized bilinearly
        (align_corners=False) after projection; the concatenation order is level L, ..., 1 as in SegFormer.

    The projections, bilinear resizes and the fusion's 1x1 convolution are all linear and act on channels
    and pixels separately, so ``linear_fuse(cat(resize(linear_ci(x_i))))`` is computed as
    ``sum_i resize(conv1x1(x_i, W_i P_i, W_i b_i))`` (+ the fusion's bias): W_i is the fusion's block of
    level i and P_i, b_i its projection. The same result (up to rounding) without the D-channel maps at
    1/4 of the image, their L * D-channel concatenation and the token transposes; the parameters are the
    published ones.
    """

    def __init__(
        self,
        in_channels: Sequence[int],
        embed_dim: int = 256,
        out_channels: int = 64,
        fuse: Literal["trans4map", "segformer"] = "trans4map",
    ) -> None:
        super().__init__()
        if len(in_channels) == 0:
            raise ValueError("SegFormerHead needs at least one input level, got in_channels=()")
        if fuse not in FUSE_MODES:
            raise ValueError(f"fuse must be one of {FUSE_MODES}, got {fuse!r}")
        self.in_channels = tuple(int(c) for c in in_channels)
        self.embed_dim = embed_dim
        self.out_channels = out_channels
        self.fuse = fuse
        for i, c in enumerate(self.in_channels):
            self.add_module(f"linear_c{i + 1}", LinearEmbed(c, embed_dim))
        concat = embed_dim * len(self.in_channels)
        if fuse == "trans4map":
            self.linear_fuse: nn.Module = nn.Conv2d(concat, out_channels, kernel_size=1)
        else:
            self.linear_fuse = ConvBNReLU(concat, embed_dim)
            self.linear_pred = nn.Conv2d(embed_dim, out_channels, kernel_size=1)

    def _check(self, features: Sequence[torch.Tensor]) -> None:
        if len(features) != len(self.in_channels):
            raise ValueError(
                f"SegFormerHead was built for {len(self.in_channels)} levels, got {len(features)} maps"
            )
        for i, (x, c) in enumerate(zip(features, self.in_channels, strict=True)):
            if x.ndim != 4 or x.shape[1] != c or x.shape[0] != features[0].shape[0]:
                raise ValueError(
                    f"level {i + 1} must have shape (N, {c}, h, w) with N = {features[0].shape[0]}, "
                    f"got {tuple(x.shape)}"
                )

    def forward(self, features: Sequence[torch.Tensor], size: Sequence[int] | None = None) -> torch.Tensor:
        self._check(features)
        size = tuple(features[0].shape[-2:]) if size is None else (int(size[0]), int(size[1]))
        fuse = self.linear_fuse if self.fuse == "trans4map" else self.linear_fuse.conv
        weight = fuse.weight.flatten(1)  # (F, L * D), the blocks of levels L, ..., 1
        levels = len(features)
        fused = None
        for i, x in enumerate(features):
            # the fusion's block of level i + 1 times the level's projection: one 1x1 conv, then the resize
            block = weight[:, (levels - 1 - i) * self.embed_dim : (levels - i) * self.embed_dim]
            proj = getattr(self, f"linear_c{i + 1}").proj
            y = F.conv2d(x, (block @ proj.weight)[:, :, None, None], block @ proj.bias)
            if tuple(y.shape[-2:]) != size:
                y = F.interpolate(y, size=size, mode="bilinear", align_corners=False)
            fused = y if fused is None else fused + y
        if self.fuse == "trans4map":
            return fused + self.linear_fuse.bias[:, None, None]
        return self.linear_pred(self.linear_fuse.act(self.linear_fuse.bn(fused)))

    def forward_published(
        self, features: Sequence[torch.Tensor], size: Sequence[int] | None = None
    ) -> torch.Tensor:
        """The head as the published code computes it (the reference of the tests and of the benchmarks'
        published step): each level's tokens (N, h * w, C_i) through ``linear_c{i}``, back to a D-channel map,
        resized to ``size``, the L maps concatenated coarsest first and fused. Same arguments, parameters
        and result (up to rounding) as :meth:`forward`."""
        self._check(features)
        size = tuple(features[0].shape[-2:]) if size is None else (int(size[0]), int(size[1]))
        projected = []
        for i, x in enumerate(features):
            n, _, h, w = x.shape
            tokens = getattr(self, f"linear_c{i + 1}").proj(x.flatten(2).transpose(1, 2))
            y = tokens.transpose(1, 2).reshape(n, self.embed_dim, h, w)
            if (h, w) != size:
                y = F.interpolate(y, size=size, mode="bilinear", align_corners=False)
            projected.append(y)
        x = self.linear_fuse(torch.cat(projected[::-1], dim=1))
        return x if self.fuse == "trans4map" else self.linear_pred(x)
