"""Fully Attentional Networks, ViT variants (FAN-T, FAN-S; Zhou et al., 2022, "Understanding the robustness
in vision transformers"), registered in timm as ``fan_tiny_12_p16_224`` and ``fan_small_12_p16_224``.

A FAN-ViT is a single-scale (stride 16) transformer:

- ``patch_embed``: conv patch embedding, four 3x3 stride-2 convs (each conv + BatchNorm, GELU between)
  going embed/8 -> embed/4 -> embed/2 -> embed channels, so tokens lie on a (ceil(H / 16), ceil(W / 16))
  grid for any input size;
- ``pos_embed``: Fourier positional encoding (XCiT's, a 1x1 conv of 64 sin/cos channels), added to the tokens;
- ``blocks``: 12 FAN blocks, each ``x + gamma1 * TokenMixing(norm1(x))`` (multi-head self-attention, q and kv
  projections) then ``x + gamma2 * ChannelProcessing(norm2(x))``: the fully-attentional channel attention
  that replaces the MLP (a sigmoid channel-attention map from softmax-normalised queries and pooled keys,
  applied to values processed by an MLP with a depthwise-conv branch, ``mlp_v``, and LayerNorm ``norm_v``);
- ``cls_attn_blocks``: two CaiT class-attention blocks over [cls token, patch tokens] (token norm on);
- ``norm`` and the classifier ``head`` on the class token.

Module names follow the official FAN code, so its state dicts load after the one rename its own
checkpoint filter does (``pos_embeder.`` -> ``pos_embed.``).

Feature pyramid (``features_only=True``): FAN is single-scale, so, as Trans4Map's published code does, the
four levels are the patch tokens after blocks 5, 8 and 12 (0-based 4, 7, 11) and after the class-attention
blocks, each reshaped to (N, embed_dim, ceil(H / 16), ceil(W / 16)); all four have ``reduction`` 16 in
``feature_info``, and the SegFormer head of :mod:`t4m.models.encoder` upsamples them to 1/4 of the image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import Any

import torch
import torch.nn.functional as F
from timm.layers import DropPath, Mlp, trunc_normal_
from timm.models import generate_default_cfgs, register_model
from timm.models.cait import ClassAttn
from torch import nn

from t4m.models.backbones._shared import ClassifierEnd, build_backbone, init_weights, local_weights_cfg

__all__ = ["FAN", "FAN_ARCHS", "FAN_LEVEL_BLOCKS"]

FAN_ARCHS: dict[str, dict[str, int]] = {
    "fan_tiny_12_p16_224": dict(embed_dim=192, depth=12, num_heads=4),
    "fan_small_12_p16_224": dict(embed_dim=384, depth=12, num_heads=8),
}
"""FAN-T and FAN-S (ViT variants, patch 16, MLP ratio 4, eta 1, token norm in the class-attention blocks)."""

FAN_LEVEL_BLOCKS: tuple[int, ...] = (4, 7, 11)
"""0-based blocks whose output tokens are pyramid levels 1-3 (level 4: after the class-attention blocks)."""

_NORM = partial(nn.LayerNorm, eps=1e-6)


def _conv3x3_bn(in_chs: int, out_chs: int) -> nn.Sequential:
    """3x3 stride-2 conv (padding 1, no bias) + BN: (N, C_in, H, W) -> (N, C_out, ceil(H/2), ceil(W/2))."""
    return nn.Sequential(
        nn.Conv2d(in_chs, out_chs, kernel_size=3, stride=2, padding=1, bias=False), nn.BatchNorm2d(out_chs)
    )


class ConvPatchEmbed(nn.Module):
    """Images (N, C, H, W) -> tokens (N, h * w, D) and (h, w) = (ceil(H / 16), ceil(W / 16))."""

    def __init__(self, in_chans: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Sequential(
            _conv3x3_bn(in_chans, embed_dim // 8),
            nn.GELU(),
            _conv3x3_bn(embed_dim // 8, embed_dim // 4),
            nn.GELU(),
            _conv3x3_bn(embed_dim // 4, embed_dim // 2),
            nn.GELU(),
            _conv3x3_bn(embed_dim // 2, embed_dim),
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, int]]:
        x = self.proj(x)
        return x.flatten(2).transpose(1, 2), (x.shape[2], x.shape[3])


class PositionalEncodingFourier(nn.Module):
    """XCiT's Fourier positional encoding: an (h, w) grid -> (N, D, h, w), a 1x1 conv of sin/cos channels."""

    def __init__(self, dim: int, hidden_dim: int = 32, temperature: float = 10000.0) -> None:
        super().__init__()
        self.token_projection = nn.Conv2d(hidden_dim * 2, dim, kernel_size=1)
        self.hidden_dim = hidden_dim
        self.temperature = temperature

    def forward(self, n: int, h: int, w: int) -> torch.Tensor:
        weight = self.token_projection.weight
        kw = {"device": weight.device, "dtype": torch.float32}
        eps, scale = 1e-6, 2 * math.pi
        y = torch.arange(1, h + 1, **kw)[:, None].expand(h, w)
        x = torch.arange(1, w + 1, **kw)[None, :].expand(h, w)
        y = y / (h + eps) * scale
        x = x / (w + eps) * scale
        dim_t = torch.arange(self.hidden_dim, **kw)
        dim_t = self.temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / self.hidden_dim)
        pos_x, pos_y = x[..., None] / dim_t, y[..., None] / dim_t
        pos_x = torch.stack((pos_x[..., 0::2].sin(), pos_x[..., 1::2].cos()), dim=3).flatten(2)
        pos_y = torch.stack((pos_y[..., 0::2].sin(), pos_y[..., 1::2].cos()), dim=3).flatten(2)
        pos = torch.cat((pos_y, pos_x), dim=2).permute(2, 0, 1)[None].to(weight.dtype)
        return self.token_projection(pos).expand(n, -1, -1, -1)


class TokenMixing(nn.Module):
    """Multi-head self-attention with ``q`` and ``kv`` projections: (N, L, C) -> (N, L, C)."""

    def __init__(self, dim: int, num_heads: int, qkv_bias: bool, attn_drop: float, proj_drop: float) -> None:
        super().__init__()
        if dim % num_heads != 0:
            raise ValueError(f"dim {dim} must be divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.attn_drop = attn_drop
        self.q = nn.Linear(dim, dim, bias=qkv_bias)
        self.kv = nn.Linear(dim, dim * 2, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(proj_drop)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, length, c = x.shape
        q = self.q(x).reshape(n, length, self.num_heads, -1).transpose(1, 2)
        kv = self.kv(x).reshape(n, length, 2, self.num_heads, -1).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(
            q, kv[0], kv[1], dropout_p=self.attn_drop if self.training else 0.0
        )
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(n, length, c)))


class DWConv(nn.Module):
    """Tokens (N, h * w, C) -> same: depthwise 3x3 ``conv1``, GELU, BatchNorm ``bn``, depthwise ``conv2``."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, kernel_size=3, padding=1, groups=dim)
        self.act = nn.GELU()
        self.bn = nn.BatchNorm2d(dim)
        self.conv2 = nn.Conv2d(dim, dim, kernel_size=3, padding=1, groups=dim)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        n, length, c = x.shape
        y = x.transpose(1, 2).reshape(n, c, h, w)
        y = self.conv2(self.bn(self.act(self.conv1(y))))
        return y.reshape(n, c, length).transpose(1, 2)


class ConvMlp(nn.Module):
    """FAN's value MLP: fc1, then ``x + gamma * dwconv(x)``, then fc2 (as in the official code, no other
    activation): (N, h * w, C) -> (N, h * w, C)."""

    def __init__(self, dim: int, hidden_dim: int, drop: float) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.dwconv = DWConv(hidden_dim)
        self.gamma = nn.Parameter(torch.ones(hidden_dim))
        self.fc2 = nn.Linear(hidden_dim, dim)
        self.drop = nn.Dropout(drop)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = self.fc1(x)
        x = self.drop(self.gamma * self.dwconv(x, h, w)) + x
        return self.drop(self.fc2(x))


class ChannelProcessing(nn.Module):
    """Fully-attentional channel mixing (FAN's replacement of the MLP): (N, h * w, C) -> (N, h * w, C).

    Per head, the channel-attention map
    sigmoid(softmax_tokens(q)^T @ mean_channels(softmax_tokens(k))) * temperature (q = Linear(x), k = x;
    shape (N, heads, C / heads, 1)) scales the values ``norm_v(mlp_v(x))`` channel-wise.
    """

    def __init__(
        self, dim: int, num_heads: int, hidden_dim: int, qkv_bias: bool, attn_drop: float, drop: float
    ):
        super().__init__()
        if dim % num_heads != 0:
            raise ValueError(f"dim {dim} must be divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.temperature = nn.Parameter(torch.ones(num_heads, 1, 1))
        self.mlp_v = ConvMlp(dim, hidden_dim, drop)
        self.norm_v = _NORM(dim)
        self.q = nn.Linear(dim, dim, bias=qkv_bias)
        self.attn_drop = nn.Dropout(attn_drop)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        n, length, c = x.shape
        q = self.q(x).reshape(n, length, self.num_heads, -1).permute(0, 2, 1, 3)  # (N, heads, L, c)
        k = x.reshape(n, length, self.num_heads, -1).permute(0, 2, 1, 3)
        q = q.softmax(dim=-2).transpose(-1, -2)  # (N, heads, c, L)
        k = k.softmax(dim=-2).mean(dim=-1, keepdim=True)  # (N, heads, L, 1)
        attn = self.attn_drop(torch.sigmoid(q @ k) * self.temperature)  # (N, heads, c, 1)
        v = self.norm_v(self.mlp_v(x, h, w)).reshape(n, length, self.num_heads, -1).permute(0, 2, 3, 1)
        return (attn * v).permute(0, 3, 1, 2).reshape(n, length, c)


class FANBlock(nn.Module):
    """Token mixing then channel processing, each pre-norm with layer scale: (N, h * w, C) -> same."""

    def __init__(
        self,
        dim: int,
        num_heads: int,
        mlp_ratio: float,
        qkv_bias: bool,
        drop: float,
        attn_drop: float,
        drop_path: float,
        eta: float,
    ) -> None:
        super().__init__()
        self.norm1 = _NORM(dim)
        self.attn = TokenMixing(dim, num_heads, qkv_bias, attn_drop, drop)
        self.drop_path = DropPath(drop_path) if drop_path > 0.0 else nn.Identity()
        self.norm2 = _NORM(dim)
        self.mlp = ChannelProcessing(dim, num_heads, int(dim * mlp_ratio), qkv_bias, attn_drop, drop)
        self.gamma1 = nn.Parameter(eta * torch.ones(dim))
        self.gamma2 = nn.Parameter(eta * torch.ones(dim))

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = x + self.drop_path(self.gamma1 * self.attn(self.norm1(x)))
        return x + self.drop_path(self.gamma2 * self.mlp(self.norm2(x), h, w))


class ClassAttentionBlock(nn.Module):
    """CaiT class attention with token norm (FAN/XCiT): [cls, patches] (N, 1 + L, C) -> same shape.

    The class token attends to all tokens; every token goes through ``norm2`` (token norm), and only the class
    token goes through the MLP.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        mlp_ratio: float,
        qkv_bias: bool,
        drop: float,
        attn_drop: float,
        eta: float,
    ) -> None:
        super().__init__()
        self.norm1 = _NORM(dim)
        self.attn = ClassAttn(
            dim, num_heads=num_heads, qkv_bias=qkv_bias, attn_drop=attn_drop, proj_drop=drop
        )
        self.norm2 = _NORM(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), drop=drop)
        self.gamma1 = nn.Parameter(eta * torch.ones(dim))
        self.gamma2 = nn.Parameter(eta * torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x_norm = self.norm1(x)
        x = x + self.gamma1 * torch.cat((self.attn(x_norm), x_norm[:, 1:]), dim=1)
        x = self.norm2(x)
        cls_token = self.gamma2 * self.mlp(x[:, :1])
        return x + torch.cat((cls_token, x[:, 1:]), dim=1)


class FAN(ClassifierEnd, nn.Module):
    """FAN-ViT with timm's model interface.

    Args:
        in_chans: input channels.
        num_classes: classifier outputs on the class token (0: none).
        embed_dim, depth, num_heads: width, number of FAN blocks and attention heads.
        mlp_ratio: hidden width of the channel-processing MLP and the class-attention MLP.
        qkv_bias: bias in the q/kv projections.
        drop_rate, attn_drop_rate: dropout rates.
        drop_path_rate: stochastic depth, the same for every FAN block (as the official code).
        cls_attn_layers: class-attention blocks.
        eta: layer-scale initial value.

    Shapes: ``forward`` (N, in_chans, H, W) -> (N, num_classes); ``forward_intermediates`` returns the levels
    (N, embed_dim, ceil(H / 16), ceil(W / 16)) selected from the four of the module docstring.
    """

    def __init__(
        self,
        in_chans: int = 3,
        num_classes: int = 1000,
        embed_dim: int = 192,
        depth: int = 12,
        num_heads: int = 4,
        mlp_ratio: float = 4.0,
        qkv_bias: bool = True,
        drop_rate: float = 0.0,
        attn_drop_rate: float = 0.0,
        drop_path_rate: float = 0.0,
        cls_attn_layers: int = 2,
        eta: float = 1.0,
    ) -> None:
        super().__init__()
        if depth <= max(FAN_LEVEL_BLOCKS):
            raise ValueError(
                f"FAN needs more than {max(FAN_LEVEL_BLOCKS)} blocks for its pyramid, got {depth}"
            )
        self.in_chans = in_chans
        self.num_classes = num_classes
        self.num_features = self.head_hidden_size = self.embed_dim = embed_dim
        self.patch_embed = ConvPatchEmbed(in_chans, embed_dim)
        self.pos_embed = PositionalEncodingFourier(embed_dim)
        self.pos_drop = nn.Dropout(drop_rate)
        self.blocks = nn.ModuleList(
            FANBlock(
                embed_dim, num_heads, mlp_ratio, qkv_bias, drop_rate, attn_drop_rate, drop_path_rate, eta
            )
            for _ in range(depth)
        )
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.cls_attn_blocks = nn.ModuleList(
            ClassAttentionBlock(embed_dim, num_heads, mlp_ratio, qkv_bias, drop_rate, attn_drop_rate, eta)
            for _ in range(cls_attn_layers)
        )
        self.norm = _NORM(embed_dim)
        self.head_drop = nn.Dropout(drop_rate)
        self.head = nn.Linear(embed_dim, num_classes) if num_classes > 0 else nn.Identity()
        modules = [*(f"blocks.{b}" for b in FAN_LEVEL_BLOCKS), "cls_attn_blocks"]
        self.feature_info = [dict(num_chs=embed_dim, reduction=16, module=m) for m in modules]
        self.num_levels = len(modules)
        trunc_normal_(self.cls_token, std=0.02)
        self.apply(init_weights)

    # ----------------------------------------------------------------------------------------------
    # timm model interface
    @torch.jit.ignore
    def no_weight_decay(self) -> set[str]:
        return {"cls_token"}

    def reset_classifier(self, num_classes: int, global_pool: str | None = None) -> None:
        """Replace ``head`` by Linear(embed_dim, num_classes) (Identity for 0); ``global_pool`` is ignored."""
        self.num_classes = num_classes
        self.head = nn.Linear(self.embed_dim, num_classes) if num_classes > 0 else nn.Identity()

    def _check_input(self, x: torch.Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != self.in_chans:
            raise ValueError(f"FAN expects images of shape (N, {self.in_chans}, H, W), got {tuple(x.shape)}")

    def _embed(self, x: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        tokens, (h, w) = self.patch_embed(x)
        pos = self.pos_embed(x.shape[0], h, w).flatten(2).transpose(1, 2)
        return self.pos_drop(tokens + pos), h, w

    def _level_blocks(self, level: int) -> range:
        starts = (0, *(b + 1 for b in FAN_LEVEL_BLOCKS))
        return range(starts[level], FAN_LEVEL_BLOCKS[level] + 1)

    def forward_stage(self, x: torch.Tensor, level: int) -> torch.Tensor:
        """Level ``level`` (0-based) of the pyramid from the previous one (level 0: from the images).

        Level 0 maps images (N, in_chans, H, W) to (N, D, h, w) with (h, w) = (ceil(H / 16), ceil(W / 16));
        levels 1..3 map (N, D, h, w) to (N, D, h, w). Used stage by stage by the RGB-D encoder.
        """
        if level == 0:
            tokens, h, w = self._embed(x)
        else:
            h, w = x.shape[-2:]
            tokens = x.flatten(2).transpose(1, 2)
        if level < len(FAN_LEVEL_BLOCKS):
            for b in self._level_blocks(level):
                tokens = self.blocks[b](tokens, h, w)
        else:
            tokens = self._class_attention(tokens)[:, 1:]
        return tokens.transpose(1, 2).reshape(x.shape[0], -1, h, w)

    def _class_attention(self, tokens: torch.Tensor) -> torch.Tensor:
        """Patch tokens (N, L, D) -> [cls, patch tokens] (N, 1 + L, D) after the class-attention blocks."""
        x = torch.cat((self.cls_token.expand(tokens.shape[0], -1, -1), tokens), dim=1)
        for blk in self.cls_attn_blocks:
            x = blk(x)
        return x

    def forward_intermediates(
        self,
        x: torch.Tensor,
        indices: int | Sequence[int] | None = None,
        norm: bool = False,
        stop_early: bool = False,
        output_fmt: str = "NCHW",
        intermediates_only: bool = False,
    ) -> list[torch.Tensor] | tuple[torch.Tensor, list[torch.Tensor]]:
        """Pyramid levels (N, D, ceil(H / 16), ceil(W / 16)) (timm's feature-getter interface).

        Args:
            x: images (N, in_chans, H, W).
            indices: levels to return: None all four, int n the last n, or a sequence of level indices.
            norm: accepted for timm compatibility; levels are raw tokens, as the published pyramid.
            stop_early, output_fmt: timm arguments; only "NCHW" is supported.
            intermediates_only: return only the list of levels; otherwise (final class token features, list).
        """
        from timm.models._features import feature_take_indices

        if output_fmt != "NCHW":
            raise ValueError(f"FAN only supports output_fmt='NCHW', got {output_fmt!r}")
        self._check_input(x)
        take, _ = feature_take_indices(self.num_levels, indices)
        levels, y = [], x
        for level in range(self.num_levels):
            y = self.forward_stage(y, level)
            if level in take:
                levels.append(y)
        if intermediates_only:
            return levels
        return self.forward_features(x), levels

    def prune_intermediate_layers(
        self, indices: int | Sequence[int] = 1, prune_norm: bool = False, prune_head: bool = True
    ) -> list[int]:
        """Drop the classifier (the pyramid keeps every block); returns the selected level indices."""
        from timm.models._features import feature_take_indices

        take, _ = feature_take_indices(self.num_levels, indices)
        if prune_head:
            self.reset_classifier(0)
        return take

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_chans, H, W) -> normalised class token (N, D)."""
        self._check_input(x)
        tokens, h, w = self._embed(x)
        for blk in self.blocks:
            tokens = blk(tokens, h, w)
        return self.norm(self._class_attention(tokens))[:, 0]


def _create_fan(variant: str, pretrained: bool = False, **kwargs: Any) -> FAN:
    return build_backbone(FAN, FAN_ARCHS, variant, pretrained, **kwargs)


default_cfgs = generate_default_cfgs(
    {
        name: local_weights_cfg(pool_size=None, crop_pct=1.0, first_conv="patch_embed.proj.0.0")
        for name in FAN_ARCHS
    }
)


@register_model
def fan_tiny_12_p16_224(pretrained: bool = False, **kwargs: Any) -> FAN:
    """FAN-T (ViT): embed 192, 12 blocks, 4 heads, patch 16."""
    return _create_fan("fan_tiny_12_p16_224", pretrained, **kwargs)


@register_model
def fan_small_12_p16_224(pretrained: bool = False, **kwargs: Any) -> FAN:
    """FAN-S (ViT): embed 384, 12 blocks, 8 heads, patch 16."""
    return _create_fan("fan_small_12_p16_224", pretrained, **kwargs)


@register_model
def fan_t(pretrained: bool = False, **kwargs: Any) -> FAN:
    """FAN-T under its short name (the paper's and t4m's config name), same as ``fan_tiny_12_p16_224``."""
    return _create_fan("fan_tiny_12_p16_224", pretrained, **kwargs)


@register_model
def fan_s(pretrained: bool = False, **kwargs: Any) -> FAN:
    """FAN-S under its short name (the paper's and t4m's config name), same as ``fan_small_12_p16_224``."""
    return _create_fan("fan_small_12_p16_224", pretrained, **kwargs)
