"""Egocentric encoder: a timm feature pyramid and SegFormer's all-MLP head, RGB or RGB-D.

``build_encoder("mit_b2")`` gives Trans4Map's encoder: MiT-B2 and a head projecting every stage to 256
channels and fusing them to 64 channels at 1/4 of the image size. Other backbones by name:

- any timm model with ``features_only`` support: its stride 4, 8, 16, 32 levels (ConvNeXt, Swin, ResNet, ...);
  Swin and ConvNeXt get the input padding and per-level norms of :mod:`t4m.models.backbones.pyramid`;
- t4m's FAN-ViTs (``fan_tiny_12_p16_224``, ``fan_small_12_p16_224``): four levels all at stride 16, which the
  head upsamples to 1/4 (see :mod:`t4m.models.backbones.fan`);
- ``rednet``: SMNet's RGB-D RedNet with its own decoder, 64 channels at 1/2 resolution, no SegFormer head
  (:class:`t4m.models.backbones.rednet.RedNetEncoder`).

RGB-D (``modality="rgbd"``, paper Sec. 3.2): a depth branch of the same architecture with a 1-channel stem;
after every stage the depth features are added to the RGB ones, the sum feeds the next RGB stage (as in
RedNet) and is the level the head fuses. With pretrained weights, the depth branch takes the file's own
depth branch (an RGB-D file, ``depth_backbone.*``: SUN-RGBD pre-training) or else starts from the RGB weights
(stem averaged: ImageNet, ADE20K).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import timm
import torch
import torch.nn.functional as F
from timm.models._features import FeatureGetterNet
from torch import nn

from t4m.compat.formats import read_state_dict
from t4m.compat.keys import backbone_layout, split_prefix
from t4m.compat.loading import LoadReport, backbone_state_from, load_state_dict
from t4m.compat.timm_features import timm_state_to_features
from t4m.models.backbones import FAN_BACKBONES, T4M_BACKBONES
from t4m.models.backbones.pyramid import (
    BackboneAdapter,
    backbone_adapter,
    forward_level,
    init_depth_from_rgb,
    num_levels,
    one_channel_stem,
)
from t4m.models.backbones.rednet import RedNetEncoder
from t4m.models.backbones.wrap import wrap_width_padding
from t4m.models.heads import SegFormerHead

__all__ = [
    "MODALITIES",
    "PYRAMID_STRIDES",
    "EgocentricEncoder",
    "build_encoder",
    "check_depth",
    "load_backbone_state_dict",
    "load_depth_branch",
]

PYRAMID_STRIDES: tuple[int, ...] = (4, 8, 16, 32)
"""Strides of the four backbone levels the head fuses (chosen automatically for other timm models)."""

MODALITIES: tuple[str, ...] = ("rgb", "rgbd")
"""Encoder input modalities: RGB only (Trans4Map's default) or RGB + depth (dual-modal)."""

OUTPUT_STRIDE = 4
"""The SegFormer-head encoders return features at 1/4 of the image size."""


def check_depth(depth: torch.Tensor | None, images: torch.Tensor) -> torch.Tensor:
    """Depth (N, 1, H, W) or (N, H, W) for images (N, 3, H, W) -> (N, 1, H, W); clear errors otherwise."""
    if depth is None:
        raise ValueError("this encoder is RGB-D (modality='rgbd'): pass depth (N, 1, H, W) beside the images")
    if depth.ndim == 3:
        depth = depth[:, None]
    expected = (images.shape[0], 1, *images.shape[2:])
    if tuple(depth.shape) != expected:
        raise ValueError(f"depth must have shape (N, 1, H, W) = {expected}, got {tuple(depth.shape)}")
    return depth.to(images.dtype)


class LevelNorm(nn.Module):
    """LayerNorm over the channels of a level: (N, h, w, C) -> (N, h, w, C) (channels-last input)."""

    def __init__(self, channels: int, eps: float) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x)


class EgocentricEncoder(nn.Module):
    """Backbone pyramid (+ optional depth branch) + SegFormer head.

    Attributes:
        backbone: a timm ``features_only`` model returning L maps (N, C_i, h_i, w_i) (NHWC for Swin).
        head: :class:`~t4m.models.heads.SegFormerHead` over those maps.
        depth_backbone: for RGB-D, the depth branch (same architecture, 1 input channel); else None.
        level_norms: LayerNorms of the levels (Swin, ConvNeXt) or None.
        modality: "rgb" or "rgbd".
        wrap: the images are 360-degree panoramas whose left and right edges meet: the backbones'
            convolutions pad the width circularly (:mod:`t4m.models.backbones.wrap`, done by
            :func:`build_encoder`) and the head resizes each level with its wrapped-around neighbours, so
            that the width must be a multiple of the deepest stride.

    Forward:
        images: (N, 3, H, W) float, ImageNet-normalised.
        depth: RGB-D only, (N, 1, H, W) or (N, H, W) normalised depth (depth / 10 m, mean 0.213, std 0.285).
        returns: (N, out_channels, ceil(H / 4), ceil(W / 4)) (for timm backbones whose first level is not
        at stride 4, the size of that level).
    """

    def __init__(
        self,
        backbone: nn.Module,
        head: SegFormerHead,
        depth_backbone: nn.Module | None = None,
        adapter: BackboneAdapter | None = None,
        wrap: bool = False,
    ) -> None:
        super().__init__()
        adapter = adapter or BackboneAdapter()
        self.wrap = bool(wrap)
        self.backbone = backbone
        self.head = head
        self.depth_backbone = depth_backbone
        self.modality = "rgb" if depth_backbone is None else "rgbd"
        self.pad_multiple = adapter.pad_multiple
        self.channels_last = adapter.channels_last
        self.reductions = tuple(int(r) for r in backbone.feature_info.reduction())
        self.level_norms = (
            nn.ModuleList(LevelNorm(c, adapter.level_norm_eps) for c in backbone.feature_info.channels())
            if adapter.level_norm_eps is not None
            else None
        )

    @property
    def out_channels(self) -> int:
        return self.head.out_channels

    def _levels(self, images: torch.Tensor, depth: torch.Tensor | None) -> list[torch.Tensor]:
        """Levels in the backbone's layout: RGB only, or RGB and depth fused by addition after every stage."""
        if depth is None:
            return list(self.backbone(images))
        levels, x, d = [], images, depth
        for level in range(num_levels(self.backbone)):
            x = forward_level(self.backbone, level, x)
            d = forward_level(self.depth_backbone, level, d)
            x = x + d
            levels.append(x)
        return levels

    def _to_nchw(self, levels: list[torch.Tensor], height: int, width: int) -> list[torch.Tensor]:
        out = []
        for i, x in enumerate(levels):
            if self.level_norms is not None:
                x = self.level_norms[i](x if self.channels_last else x.permute(0, 2, 3, 1))
                x = x.permute(0, 3, 1, 2)
            elif self.channels_last:
                x = x.permute(0, 3, 1, 2)
            if self.pad_multiple > 1:
                r = self.reductions[i]
                x = x[..., : math.ceil(height / r), : math.ceil(width / r)]
            out.append(x)  # any layout: the head's convolutions take channels-last maps as they are
        return out

    def forward(self, images: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(images.shape)}")
        if self.modality == "rgbd":
            depth = check_depth(depth, images)
        elif depth is not None:
            raise ValueError(
                "this encoder is RGB only (modality='rgb'): build it with modality='rgbd' for depth"
            )
        height, width = images.shape[-2:]
        multiple = math.lcm(max(self.reductions), self.pad_multiple)
        if self.wrap and (width % multiple or any(max(self.reductions) % r for r in self.reductions)):
            raise ValueError(
                f"encoder wrap=true needs panoramas whose width is a multiple of {multiple} (the deepest "
                f"stride and the backbone's input padding), got {width}: resize the frames, or set wrap=false"
            )
        if self.pad_multiple > 1:
            pad = (0, -width % self.pad_multiple, 0, -height % self.pad_multiple)
            images = nn.functional.pad(images, pad)
            depth = None if depth is None else nn.functional.pad(depth, pad)
        levels = self._to_nchw(self._levels(images, depth), height, width)
        size = None
        single_scale = self.reductions[0] != OUTPUT_STRIDE and max(self.reductions) == min(self.reductions)
        if single_scale:
            size = (math.ceil(height / OUTPUT_STRIDE), math.ceil(width / OUTPUT_STRIDE))  # (FAN)
        if not self.wrap:
            return self.head(levels, size=size)
        return self._wrapped_head(levels, size, OUTPUT_STRIDE if single_scale else self.reductions[0])

    def _wrapped_head(
        self, levels: list[torch.Tensor], size: tuple[int, int] | None, out_stride: int
    ) -> torch.Tensor:
        """The head over levels padded circularly along the width by ``deepest / r_i`` columns (one column
        of the deepest level: what a bilinear resize reads beyond an edge), output cropped back: each
        resize then interpolates across the seam as inside the image. Levels (N, C_i, h_i, w_i) of an image
        whose width :meth:`forward` checked to be a multiple of the deepest stride."""
        deepest = max(self.reductions)
        pads = [deepest // r for r in self.reductions]
        levels = [F.pad(x, (p, p, 0, 0), mode="circular") for x, p in zip(levels, pads, strict=True)]
        crop = deepest // out_stride
        if size is not None:
            size = (size[0], size[1] + 2 * crop)
        return self.head(levels, size=size)[..., crop:-crop]

    @torch.no_grad()
    def init_depth_from_rgb(self) -> None:
        """Initialise the depth branch from the RGB branch's weights (stem kernel averaged to 1 channel)."""
        if self.depth_backbone is None:
            raise ValueError("this encoder is RGB only: it has no depth branch to initialise")
        init_depth_from_rgb(self.depth_backbone, self.backbone)


def _create_backbone(name: str, drop_path_rate: float, kwargs: dict[str, Any]) -> nn.Module:
    """timm ``features_only`` model; without user ``out_indices`` its levels are those of stride 4..32.

    t4m's FAN-ViTs keep their four stride-16 levels.
    """
    backbone = timm.create_model(
        name, pretrained=False, features_only=True, drop_path_rate=drop_path_rate, **kwargs
    )
    reductions = backbone.feature_info.reduction()
    if "out_indices" in kwargs or tuple(reductions) == PYRAMID_STRIDES or name in FAN_BACKBONES:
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


def load_backbone_state_dict(
    backbone: nn.Module,
    path: str | Path,
    strict: bool = True,
    name: str | None = None,
    create_kwargs: dict[str, Any] | None = None,
) -> LoadReport:
    """Load a local weight file into a feature backbone built by :func:`build_encoder`.

    The format is recognised from the keys: a plain state dict or timm checkpoint (``state_dict`` /
    ``model`` / ``state_dict_ema`` wrappers, ``module.`` removed), an official MiT ImageNet file
    (``mit_b*.pth``; its classifier ``head.*`` is ignored), a SegFormer ADE20K file (``backbone.*``;
    ``decode_head.*`` ignored), a published Trans4Map checkpoint or a t4m one (their encoder's backbone).
    t4m's MiT / FAN take it through :func:`t4m.compat.backbone_state_from`; timm's own feature models
    (Swin, ConvNeXt, ResNet, ...) take classifier files, official Swin / ConvNeXt releases included, through
    :func:`t4m.compat.timm_features.timm_state_to_features`. The file is read with
    ``torch.load(weights_only=True)``.

    Args:
        backbone: the feature model (``EgocentricEncoder.backbone``).
        path: the weight file.
        strict: refuse missing, unexpected or mis-shaped keys (one error listing them); False loads what
            fits and reports the rest.
        name: timm model name of ``backbone`` (needed for timm's feature models).
        create_kwargs: the ``timm.create_model`` arguments ``backbone`` was built with.

    Returns:
        The :class:`t4m.compat.LoadReport`.

    Raises:
        FileNotFoundError: ``path`` is not a file.
        ValueError: the file is corrupt or holds no state dict.
        t4m.compat.CheckpointMismatchError: (a RuntimeError) keys or shapes do not match and ``strict``.
    """
    if isinstance(backbone, FeatureGetterNet):
        state = backbone_state_from(path, backbone)
    else:
        state = read_state_dict(path)
        state, _ = split_prefix(state, backbone_layout(state).prefix)
        if name is not None and not set(state) <= set(backbone.state_dict()):
            state = timm_state_to_features(state, backbone, name, create_kwargs or {})
    return load_state_dict(backbone, state, strict=strict, source=str(path))


DEPTH_BRANCH_PREFIXES: tuple[str, ...] = (
    "net.encoder.depth_backbone.",
    "encoder.depth_backbone.",
    "depth_backbone.",
)
"""Where an RGB-D weight file keeps its depth branch: a t4m checkpoint, a t4m model, an encoder state dict."""


def load_depth_branch(depth_backbone: nn.Module, path: str | Path, strict: bool = True) -> LoadReport | None:
    """Load the depth branch stored in an RGB-D weight file (e.g. SUN-RGBD pre-training), if it has one.

    The file keeps the branch under one of :data:`DEPTH_BRANCH_PREFIXES` (the layout of a t4m RGB-D encoder,
    ``backbone.*`` beside ``depth_backbone.*``); a 3-channel stem is averaged to the branch's 1 channel
    (:func:`~t4m.models.backbones.pyramid.one_channel_stem`).

    Returns:
        The :class:`t4m.compat.LoadReport`, or None when the file holds no depth branch (the caller then
        initialises it from the RGB weights, as for ImageNet / ADE20K files).
    """
    state = read_state_dict(path)
    for prefix in DEPTH_BRANCH_PREFIXES:
        part, _ = split_prefix(state, prefix)
        if part:
            aligned = one_channel_stem(backbone_state_from(part, depth_backbone), depth_backbone)
            return load_state_dict(depth_backbone, aligned, strict=strict, source=f"{path} ({prefix}*)")
    return None


def _build_rednet(
    pretrained: Path | None, strict: bool, out_channels: int, drop_path_rate: float, kwargs: dict
) -> RedNetEncoder:
    if out_channels != RedNetEncoder.out_channels:
        raise ValueError(
            f"rednet returns {RedNetEncoder.out_channels} channels, got out_channels={out_channels}"
        )
    encoder = RedNetEncoder(drop_path_rate=drop_path_rate, **kwargs)
    if pretrained is not None:
        state = backbone_state_from(pretrained, encoder.rednet)
        own = encoder.rednet.state_dict()
        classifier = ("final_deconv.", "out5_conv.", "out4_conv.", "out3_conv.", "out2_conv.")
        state = {k: v for k, v in state.items() if k in own or not k.startswith(classifier)}
        load_state_dict(encoder.rednet, state, strict=strict, source=str(pretrained))
    return encoder


def build_encoder(
    backbone: str = "mit_b0",
    pretrained: str | Path | None = None,
    head_dim: int = 256,
    out_channels: int = 64,
    drop_path_rate: float = 0.1,
    fuse: Literal["trans4map", "segformer"] = "trans4map",
    modality: Literal["rgb", "rgbd"] = "rgb",
    pretrained_strict: bool = True,
    torch_compile: bool = False,
    wrap: bool = False,
    **backbone_kwargs: Any,
) -> EgocentricEncoder | RedNetEncoder:
    """Build the egocentric encoder.

    Args:
        backbone: t4m's ``mit_b0`` .. ``mit_b5``, ``fan_tiny_12_p16_224``, ``fan_small_12_p16_224``,
            ``rednet``, or any timm model with ``features_only`` support (its stride 4, 8, 16, 32 levels are
            used unless ``out_indices`` is given). Default ``mit_b0``.
        pretrained: path of a local weight file for the backbone (never downloaded), loaded through
            :mod:`t4m.compat` (see :func:`load_backbone_state_dict`: plain / timm / official MiT, Swin and
            ConvNeXt / SegFormer / Trans4Map / t4m files). With ``modality="rgbd"`` the depth branch is
            loaded from the file's own depth branch when it has one (``depth_backbone.*``, e.g. SUN-RGBD
            pre-training, :func:`load_depth_branch`), else initialised from the RGB weights (stem averaged).
        head_dim: per-level projection width D of the head (256 for MiT, 768 for ConvNeXt / Swin, 64 for
            FAN in Trans4Map); unused by ``rednet``.
        out_channels: encoder output channels (64 in Trans4Map).
        drop_path_rate: stochastic depth of the backbone.
        fuse: head fusion variant, see :mod:`t4m.models.heads`.
        modality: "rgb" (images only) or "rgbd" (a depth branch, additive fusion after every stage);
            ``rednet`` is always "rgbd".
        pretrained_strict: refuse weights with missing, unexpected or mis-shaped keys (one error listing
            them); False loads what fits and logs what was skipped.
        torch_compile: compile the encoder's forward with ``torch.compile`` (``nn.Module.compile``: the
            parameter names stay as they are); the first step takes minutes. See ``conf/trainer/gpu.yaml``.
        wrap: the frames are 360-degree panoramas: convolutions pad the width circularly and the head
            resizes across the seam (:class:`EgocentricEncoder`'s ``wrap``; exact roll equivariance for MiT,
            partial for backbones with other width-dependent layers). Not for ``rednet``.
        **backbone_kwargs: passed to ``timm.create_model`` (for ``rednet``: :class:`RedNetEncoder`).

    Returns:
        :class:`EgocentricEncoder` mapping (N, 3, H, W) [+ depth] -> (N, out_channels, ceil(H / 4),
        ceil(W / 4)), or for ``rednet`` a :class:`RedNetEncoder` -> (N, 64, ceil(H / 2), ceil(W / 2)).

    Raises:
        ValueError: unknown backbone name or modality, or a backbone without the four pyramid strides.
        FileNotFoundError: ``pretrained`` is not a file.
    """
    if modality not in MODALITIES:
        raise ValueError(f"modality must be one of {MODALITIES}, got {modality!r}")
    if backbone != "rednet" and not timm.is_model(backbone):
        raise ValueError(
            f"unknown backbone {backbone!r}: t4m's backbones are {', '.join(T4M_BACKBONES)}, "
            f"{', '.join(FAN_BACKBONES)} and rednet; any timm model with features_only support is accepted "
            "too (see timm.list_models())"
        )
    if pretrained is not None and not Path(pretrained).is_file():
        raise FileNotFoundError(f"pretrained backbone weights not found: {pretrained} is not a file")
    pretrained = None if pretrained is None else Path(pretrained)
    if backbone == "rednet":
        if wrap:
            raise ValueError("rednet cannot wrap panoramas around (wrap=true): choose another backbone")
        if modality != "rgbd":
            raise ValueError(
                "rednet is SMNet's RGB-D encoder: it needs modality='rgbd' (in Hydra: model.modality=rgbd)"
            )
        rednet = _build_rednet(
            pretrained, pretrained_strict, out_channels, drop_path_rate, dict(backbone_kwargs)
        )
        return _compiled(rednet, torch_compile)
    adapter = backbone_adapter(backbone)
    kwargs = {**dict(adapter.kwargs), **backbone_kwargs}
    net = _create_backbone(backbone, drop_path_rate, kwargs)
    if pretrained is not None:
        load_backbone_state_dict(net, pretrained, pretrained_strict, backbone, kwargs)
    depth_net = None
    if modality == "rgbd":
        depth_kwargs = {**kwargs, "out_indices": net.feature_info.out_indices, "in_chans": 1}
        depth_net = _create_backbone(backbone, drop_path_rate, depth_kwargs)
    head = SegFormerHead(
        net.feature_info.channels(), embed_dim=head_dim, out_channels=out_channels, fuse=fuse
    )
    if wrap:
        for branch in (net, depth_net):
            if branch is not None:
                wrap_width_padding(branch)
    encoder = EgocentricEncoder(net, head, depth_backbone=depth_net, adapter=adapter, wrap=wrap)
    rgbd_pretrained = depth_net is not None and pretrained is not None
    if rgbd_pretrained and load_depth_branch(depth_net, pretrained, pretrained_strict) is None:
        encoder.init_depth_from_rgb()
    return _compiled(encoder, torch_compile)


def _compiled(encoder: nn.Module, torch_compile: bool) -> nn.Module:
    """``encoder`` with its forward compiled in place (``nn.Module.compile``) when asked."""
    if torch_compile:
        encoder.compile()
    return encoder
