"""What the Mix Transformer and FAN-ViT share: the official weight init, the classifier end of timm's model
interface (``get_classifier``, ``forward_head``, ``forward``), model creation and the pretrained cfg."""

from __future__ import annotations

import math
from typing import Any

import torch
from timm.data import IMAGENET_DEFAULT_MEAN, IMAGENET_DEFAULT_STD
from timm.layers import trunc_normal_
from timm.models import build_model_with_cfg
from torch import nn


def init_weights(m: nn.Module) -> None:
    """SegFormer's and FAN's official init: Linear trunc-normal(0.02), zero bias; LayerNorm (1, 0); Conv
    He-normal (fan-out), zero bias. Applied with ``model.apply(init_weights)``."""
    if isinstance(m, nn.Linear):
        trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
    elif isinstance(m, nn.Conv2d):
        fan_out = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
        nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / fan_out))
        if m.bias is not None:
            nn.init.zeros_(m.bias)


class ClassifierEnd:
    """Mixin (before ``nn.Module``): ``forward`` = ``forward_head(forward_features(x))``, where
    ``forward_head`` is ``head(head_drop(pool(features)))``.

    The model defines ``forward_features``, the modules ``head_drop`` and ``head``, and :meth:`pool`.
    """

    head: nn.Module
    head_drop: nn.Module

    def pool(self, x: torch.Tensor) -> torch.Tensor:
        """``forward_features`` output -> (N, C) classifier input; identity here."""
        return x

    def get_classifier(self) -> nn.Module:
        return self.head

    def forward_head(self, x: torch.Tensor, pre_logits: bool = False) -> torch.Tensor:
        """``forward_features`` output -> logits (N, num_classes), or pooled (N, C) when ``pre_logits``."""
        x = self.head_drop(self.pool(x))
        return x if pre_logits else self.head(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_head(self.forward_features(x))


def build_backbone(
    cls: type[nn.Module], archs: dict[str, dict[str, Any]], variant: str, pretrained: bool, **kwargs: Any
) -> Any:
    """``build_model_with_cfg`` of ``cls`` with the architecture ``archs[variant]`` (``kwargs`` override it).

    ``features_only`` models are timm feature getters over ``forward_intermediates``; ``out_indices``
    defaults to all four levels.
    """
    out_indices = kwargs.pop("out_indices", (0, 1, 2, 3))
    return build_model_with_cfg(
        cls,
        variant,
        pretrained,
        feature_cfg=dict(out_indices=out_indices, feature_cls="getter"),
        **{**archs[variant], **kwargs},
    )


def local_weights_cfg(**kwargs: Any) -> dict[str, Any]:
    """timm pretrained cfg of an ImageNet-1k, 224 x 224 classifier (``head``); ``kwargs`` add/override keys.

    No url / hf_hub_id: pretrained weights only ever come from a local file
    (``pretrained_cfg_overlay=dict(file=...)``).
    """
    return {
        "url": "",
        "num_classes": 1000,
        "input_size": (3, 224, 224),
        "interpolation": "bicubic",
        "mean": IMAGENET_DEFAULT_MEAN,
        "std": IMAGENET_DEFAULT_STD,
        "classifier": "head",
        **kwargs,
    }
