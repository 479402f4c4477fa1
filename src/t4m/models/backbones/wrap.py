"""Horizontal wrap-around for 360-degree panoramas: convolutions that pad circularly along the width.

A panorama's left and right edges are neighbours. Zero padding makes the backbone see a seam there; this
module turns each ``nn.Conv2d`` with symmetric zero padding ``(ph, pw)`` into one that pads the width
circularly by ``pw`` (a forward pre-hook, so the parameters and their state-dict keys stay as they are)
and the height with zeros by ``ph`` as before.

Why convert the convolutions instead of padding the input by a margin and cropping the features: MiT's
attention is global, so extra copies of columns would change every token's attention; with the convolutions
converted the network sees the panorama as a cylinder, and MiT (convolutions, global attention and
pointwise layers only) becomes exactly equivariant to rolls along the width by a multiple of its deepest
stride (32 pixels). ``nn.Conv2d``'s own ``padding_mode="circular"`` would wrap the height too. Other
width-dependent layers (pooling with padding, Swin's windows, a backbone adapter's zero padding to a multiple)
are left as they are: for such backbones the wrap is partial.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["WrapWidth", "wrap_width_padding"]


class WrapWidth:
    """Forward pre-hook of a convolution: pad its input ``(N, C, h, w)`` circularly by ``pad`` columns on
    each side (a plain object, so that modules carrying it deep-copy and pickle)."""

    def __init__(self, pad: int) -> None:
        self.pad = int(pad)

    def __call__(self, module: nn.Module, args: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        x = args[0]
        if x.shape[-1] < self.pad:
            raise ValueError(
                f"a wrapped convolution pads {self.pad} columns circularly but its input is only "
                f"{x.shape[-1]} wide; use wider panoramas (or encoder wrap=false)"
            )
        return (F.pad(x, (self.pad, self.pad, 0, 0), mode="circular"), *args[1:])


def wrap_width_padding(module: nn.Module) -> int:
    """Make every ``nn.Conv2d`` of ``module`` with zero padding along the width pad circularly there.

    Args:
        module: a backbone (modified in place).

    Returns:
        The number of convolutions converted.

    Raises:
        ValueError: a convolution pads by ``"same"``/``"valid"`` strings or with another padding mode; such
            a backbone cannot wrap by this conversion.
    """
    converted = 0
    for name, conv in module.named_modules():
        if not isinstance(conv, nn.Conv2d):
            continue
        if isinstance(conv.padding, str) or conv.padding_mode != "zeros":
            raise ValueError(
                f"convolution {name!r} pads with {conv.padding!r} / padding_mode={conv.padding_mode!r}: only "
                "symmetric zero padding can be made to wrap around; use encoder wrap=false for this backbone"
            )
        pad_h, pad_w = conv.padding
        if pad_w == 0:
            continue
        conv.padding = (pad_h, 0)
        conv.register_forward_pre_hook(WrapWidth(pad_w))
        converted += 1
    return converted
