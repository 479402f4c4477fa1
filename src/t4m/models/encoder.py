"""Egocentric encoder: a timm feature pyramid (strides 4, 8, 16, 32) and SegFormer's all-MLP head.

``build_encoder("mit_b2")`` gives Trans4Map's encoder: MiT-B2 and a head projecting every stage to 256
channels and fusing them to 64 channels at 1/4 of the image size.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import timm
import torch
from timm.models._features import FeatureGetterNet
from torch import nn

from t4m.models.backbones import T4M_BACKBONES
from t4m.models.heads import SegFormerHead

__all__ = ["PYRAMID_STRIDES", "EgocentricEncoder", "build_encoder", "load_backbone_state_dict"]

PYRAMID_STRIDES: tuple[int, ...] = (4, 8, 16, 32)
"""Strides of the four backbone levels the head fuses (chosen automatically for other timm models)."""


class EgocentricEncoder(nn.Module):
    """Backbone pyramid + SegFormer head.

    Attributes:
        backbone: a timm ``features_only`` model returning L maps (N, C_i, h_i, w_i).
        head: :class:`~t4m.models.heads.SegFormerHead` over those maps.

    Forward:
        images: (N, 3, H, W) float, ImageNet-normalised.
        returns: (N, out_channels, h_1, w_1), for MiT (and any stride-4 first level) h_1 = ceil(H / 4),
        w_1 = ceil(W / 4).
    """

    def __init__(self, backbone: nn.Module, head: SegFormerHead) -> None:
        super().__init__()
        self.backbone = backbone
        self.head = head

    @property
    def out_channels(self) -> int:
        return self.head.out_channels

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(images.shape)}")
        return self.head(self.backbone(images))


def _create_backbone(name: str, drop_path_rate: float, kwargs: dict[str, Any]) -> nn.Module:
    """timm ``features_only`` model; without user ``out_indices`` its levels are those of stride 4..32."""
    backbone = timm.create_model(
        name, pretrained=False, features_only=True, drop_path_rate=drop_path_rate, **kwargs
    )
    reductions = backbone.feature_info.reduction()
    if "out_indices" in kwargs or tuple(reductions) == PYRAMID_STRIDES:
        return backbone
    missing = [s for s in PYRAMID_STRIDES if s not in reductions]
    if missing:
        raise ValueError(
            f"backbone {name!r} has feature strides {reductions}, missing {missing}; pass out_indices=... "
            "to choose the levels the head fuses"
        )
    # deepest level at each stride
    levels = [max(i for i, r in enumerate(reductions) if r == s) for s in PYRAMID_STRIDES]
    out_indices = tuple(backbone.feature_info.out_indices[i] for i in levels)
    return timm.create_model(
        name,
        pretrained=False,
        features_only=True,
        drop_path_rate=drop_path_rate,
        out_indices=out_indices,
        **kwargs,
    )


def load_backbone_state_dict(backbone: nn.Module, path: str | Path) -> None:
    """Load a local state-dict file into a feature backbone built by :func:`build_encoder`.

    The file holds a plain state dict of the underlying model (t4m/timm keys; for MiT these are the
    official keys), optionally under a ``state_dict`` key; classifier keys ``head.*`` (as in the official
    ``mit_b*.pth`` files) are ignored. Loading is strict otherwise: missing or unexpected keys raise.

    Raises:
        FileNotFoundError: ``path`` is not a file.
        TypeError: the backbone is not a getter-style feature model (t4m's MiT and timm's ViT-like models).
        RuntimeError: keys or shapes do not match.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"pretrained backbone weights not found: {path} is not a file")
    if not isinstance(backbone, FeatureGetterNet):
        raise TypeError(
            f"load_backbone_state_dict needs a getter-style feature model, got {type(backbone).__name__}"
        )
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise TypeError(f"{path} does not hold a state dict (got {type(state).__name__})")
    state = {k: v for k, v in state.items() if not k.startswith("head.")}
    backbone.model.load_state_dict(state, strict=True)


def build_encoder(
    backbone: str = "mit_b0",
    pretrained: str | Path | None = None,
    head_dim: int = 256,
    out_channels: int = 64,
    drop_path_rate: float = 0.1,
    fuse: Literal["trans4map", "segformer"] = "trans4map",
    **backbone_kwargs: Any,
) -> EgocentricEncoder:
    """Build the egocentric encoder.

    Args:
        backbone: timm model name: t4m's ``mit_b0`` .. ``mit_b5`` or any timm model with ``features_only``
            support (its stride 4, 8, 16, 32 levels are used unless ``out_indices`` is given).
        pretrained: path of a local state-dict file for the backbone (never downloaded). For getter-style
            backbones (MiT) it is loaded strictly by :func:`load_backbone_state_dict`; for other timm models
            through timm's own loader (``pretrained_cfg_overlay=dict(file=...)``, checkpoint filters applied,
            classifier dropped).
        head_dim: per-level projection width D of the head (256 for MiT in Trans4Map).
        out_channels: encoder output channels (64 in Trans4Map).
        drop_path_rate: stochastic depth of the backbone.
        fuse: head fusion variant, see :mod:`t4m.models.heads`.
        **backbone_kwargs: passed to ``timm.create_model``.

    Returns:
        :class:`EgocentricEncoder` mapping (N, 3, H, W) -> (N, out_channels, ceil(H / 4), ceil(W / 4)).

    Raises:
        ValueError: unknown backbone name, or a backbone without the four pyramid strides.
        FileNotFoundError: ``pretrained`` is not a file.
    """
    if not timm.is_model(backbone):
        raise ValueError(
            f"unknown backbone {backbone!r}: t4m's backbones are {', '.join(T4M_BACKBONES)}; any timm model "
            "with features_only support is accepted too (see timm.list_models())"
        )
    if pretrained is not None and not Path(pretrained).is_file():
        raise FileNotFoundError(f"pretrained backbone weights not found: {pretrained} is not a file")
    kwargs = dict(backbone_kwargs)
    net = _create_backbone(backbone, drop_path_rate, kwargs)
    if pretrained is not None:
        if isinstance(net, FeatureGetterNet):
            load_backbone_state_dict(net, pretrained)
        else:
            kwargs["out_indices"] = net.feature_info.out_indices
            net = timm.create_model(
                backbone,
                pretrained=True,
                pretrained_cfg_overlay=dict(file=str(pretrained)),
                features_only=True,
                drop_path_rate=drop_path_rate,
                **kwargs,
            )
    head = SegFormerHead(
        net.feature_info.channels(), embed_dim=head_dim, out_channels=out_channels, fuse=fuse
    )
    return EgocentricEncoder(net, head)
