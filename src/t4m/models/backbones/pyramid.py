"""What the encoder needs to know about a backbone family, and running a feature model level by level.

- :func:`backbone_adapter`: per-family input padding and per-level norms (Swin, ConvNeXt), so that every
  backbone takes any input size and yields levels of (ceil(H / r), ceil(W / r)).
- :func:`forward_level`: one pyramid level of a timm feature model from the previous one, which the RGB-D
  encoder needs to add the depth features into the RGB stream after every stage.
- :func:`init_depth_from_rgb`: initialise a 1-channel depth branch from the RGB one (stem averaged);
  :func:`one_channel_stem` fits any RGB-stem weights to a depth branch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from timm.models._features import FeatureDictNet, FeatureGetterNet
from torch import nn

__all__ = [
    "BackboneAdapter",
    "backbone_adapter",
    "forward_level",
    "init_depth_from_rgb",
    "num_levels",
    "one_channel_stem",
]


@dataclass(frozen=True)
class BackboneAdapter:
    """How the encoder wraps a backbone family.

    Attributes:
        pad_multiple: inputs are zero-padded (bottom, right) to a multiple of this; the levels are cropped
            back to (ceil(H / r), ceil(W / r)).
        level_norm_eps: if not None, a LayerNorm (this eps) over the channels of every level, as the
            published segmentation backbones of Swin and ConvNeXt have (``norm0`` .. ``norm3``; timm's
            feature models end without them).
        channels_last: the feature model returns (N, h, w, C) levels (timm's Swin).
        kwargs: extra ``timm.create_model`` arguments.
    """

    pad_multiple: int = 1
    level_norm_eps: float | None = None
    channels_last: bool = False
    kwargs: tuple[tuple[str, object], ...] = ()


_ADAPTERS: tuple[tuple[str, BackboneAdapter], ...] = (
    # Swin: the published backbone pads the input to the patch size (4); timm pads windows and odd merges
    # itself once its input-size check is off (strict_img_size=False builds the shift masks per input).
    ("swin", BackboneAdapter(4, 1e-5, True, (("strict_img_size", False),))),
    # ConvNeXt: 4x4/4 stem and 2x2/2 downsampling floor odd sizes; pad to the total stride instead.
    ("convnext", BackboneAdapter(32, 1e-6)),
)


def backbone_adapter(name: str) -> BackboneAdapter:
    """The :class:`BackboneAdapter` of a timm model name (default: no padding, no level norms)."""
    for prefix, adapter in _ADAPTERS:
        if name.startswith(prefix):
            return adapter
    return BackboneAdapter()


def num_levels(net: nn.Module) -> int:
    """Number of pyramid levels of a timm feature model."""
    return len(net.feature_info.out_indices)


def _segments(net: FeatureDictNet) -> list[list[nn.Module]]:
    """The modules of a hook-free timm feature model grouped by the level they end with."""
    segments: list[list[nn.Module]] = [[]]
    for name, module in net.items():
        segments[-1].append(module)
        if name in net.return_layers:
            segments.append([])
    return segments[:-1]


def forward_level(net: nn.Module, level: int, x: torch.Tensor) -> torch.Tensor:
    """Level ``level`` (0-based) of a timm feature model from level ``level - 1`` (level 0: from the images).

    Maps are in the model's own layout (NHWC for timm's Swin). Supported: getter-style models whose
    ``model`` has ``forward_stage(x, level)`` (t4m's MiT and FAN) and hook-free ``FeatureListNet`` /
    ``FeatureDictNet`` models (ResNet, ConvNeXt, Swin and most timm CNNs).

    Raises:
        TypeError: another kind of feature model.
    """
    if isinstance(net, FeatureGetterNet) and hasattr(net.model, "forward_stage"):
        return net.model.forward_stage(x, level)
    if isinstance(net, FeatureDictNet):
        for module in _segments(net)[level]:
            x = module(x)
        return x
    raise TypeError(
        f"cannot run {type(net).__name__} level by level for RGB-D fusion; supported are t4m's MiT / FAN and "
        "timm FeatureListNet backbones (ResNet, ConvNeXt, Swin, ...)"
    )


@torch.no_grad()
def one_channel_stem(state: Mapping[str, torch.Tensor], depth_net: nn.Module) -> dict[str, torch.Tensor]:
    """``state`` made to fit a 1-channel depth branch: a kernel whose shape differs from ``depth_net``'s only
    in its input channels (an RGB stem, (C, 3, k, k) for (C, 1, k, k)) is averaged over them; every other
    tensor is returned unchanged (so a strict load still reports what does not fit)."""
    expected = depth_net.state_dict()
    out = dict(state)
    for key, source in state.items():
        target = expected.get(key)
        if (
            target is not None
            and source.shape != target.shape
            and source.ndim == 4
            and target.shape[1] == 1
            and source.shape[:1] + source.shape[2:] == target.shape[:1] + target.shape[2:]
        ):
            out[key] = source.mean(dim=1, keepdim=True)
    return out


def init_depth_from_rgb(depth_net: nn.Module, rgb_net: nn.Module) -> None:
    """Copy the RGB branch's weights into the depth branch of the same architecture.

    Every tensor is copied; the stem, whose input channels differ (3 for RGB, 1 for depth), gets the RGB
    kernel averaged over its input channels (:func:`one_channel_stem`).

    Raises:
        ValueError: the branches' keys differ, or a shape differs other than in the stem's input channels.
    """
    rgb = one_channel_stem(rgb_net.state_dict(), depth_net)
    depth = depth_net.state_dict()
    if set(rgb) != set(depth):
        missing = sorted(set(rgb) ^ set(depth))[:5]
        raise ValueError(f"the depth and RGB branches have different keys (e.g. {missing})")
    for key, target in depth.items():
        source = rgb[key]
        if source.shape != target.shape:
            raise ValueError(f"{key}: RGB shape {tuple(source.shape)} vs depth {tuple(target.shape)}")
        target.copy_(source)
