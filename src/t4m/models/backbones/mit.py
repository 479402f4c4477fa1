"""Mix Transformer (MiT-B0..B5), the hierarchical backbone of SegFormer (Xie et al., 2021).

Four stages with strides 4, 8, 16 and 32. Each stage is an overlapping patch embedding (a strided
convolution, 7x7/4 for the first stage and 3x3/2 after it, padding k // 2), a stack of transformer
blocks with spatial-reduction attention and a Mix-FFN (fc1, depthwise 3x3 conv, GELU, fc2), and a
LayerNorm. Module names equal the official MiT ones, so official state dicts (``mit_b{0..5}.pth``)
load without renaming: ``patch_embed{s}.{proj,norm}``, ``block{s}.{j}.{norm1,attn.{q,kv,sr,norm,proj},
norm2,mlp.{fc1,dwconv.dwconv,fc2}}``, ``norm{s}`` and the classifier ``head``.

The models are registered in timm as ``mit_b0`` .. ``mit_b5`` when this module is imported (``import t4m``
does so), and support ``timm.create_model(name, features_only=True, out_indices=...)``, which returns
the normalised stage outputs (N, C_s, ceil(H / r_s), ceil(W / r_s)) for r_s = 4, 8, 16, 32.
No pretrained weights are fetched from the network: ``pretrained=True`` needs a local file, passed as
``pretrained_cfg_overlay=dict(file=PATH)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import torch
import torch.nn.functional as F
from timm.layers import DropPath, calculate_drop_path_rates
from timm.models import checkpoint, generate_default_cfgs, register_model
from timm.models._features import feature_take_indices
from torch import nn

from t4m.models.backbones._shared import ClassifierEnd, build_backbone, init_weights, local_weights_cfg

__all__ = ["MixTransformer"]

MIT_ARCHS: dict[str, dict[str, tuple[int, ...]]] = {
    "mit_b0": dict(embed_dims=(32, 64, 160, 256), depths=(2, 2, 2, 2)),
    "mit_b1": dict(embed_dims=(64, 128, 320, 512), depths=(2, 2, 2, 2)),
    "mit_b2": dict(embed_dims=(64, 128, 320, 512), depths=(3, 4, 6, 3)),
    "mit_b3": dict(embed_dims=(64, 128, 320, 512), depths=(3, 4, 18, 3)),
    "mit_b4": dict(embed_dims=(64, 128, 320, 512), depths=(3, 8, 27, 3)),
    "mit_b5": dict(embed_dims=(64, 128, 320, 512), depths=(3, 6, 40, 3)),
}
"""Stage widths and depths of the six MiT sizes (heads, sr ratios and MLP ratio are shared)."""

_BLOCK_NORM = partial(nn.LayerNorm, eps=1e-6)  # blocks and stage norms (SegFormer's norm_layer)
_EMBED_NORM_EPS = 1e-5  # patch-embedding and spatial-reduction norms (PyTorch default)


def tokens_to_map(tokens: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Tokens (N, h * w, C) -> map (N, C, h, w), a channels-last view (row-major tokens are NHWC memory).

    The MiT's convolutions (patch embeddings, spatial reduction, depthwise 3x3) run on such views and return
    channels-last maps, so that neither direction copies (NCHW would need a transpose copy each way).
    """
    return tokens.reshape(tokens.shape[0], h, w, tokens.shape[2]).permute(0, 3, 1, 2)


def map_to_tokens(x: torch.Tensor) -> torch.Tensor:
    """Map (N, C, h, w) -> tokens (N, h * w, C) (a view of a channels-last map, a copy otherwise)."""
    return x.permute(0, 2, 3, 1).reshape(x.shape[0], -1, x.shape[1])


class OverlapPatchEmbed(nn.Module):
    """Overlapping patch embedding: strided conv (padding k // 2) then LayerNorm over channels.

    Input (N, C_in, H, W) -> tokens (N, h * w, C_out) with h = ceil(H / stride), w = ceil(W / stride)
    for the odd kernel sizes used here, returned together with (h, w).
    """

    def __init__(self, in_chans: int, embed_dim: int, patch_size: int, stride: int, **dd: Any) -> None:
        super().__init__()
        self.proj = nn.Conv2d(
            in_chans, embed_dim, kernel_size=patch_size, stride=stride, padding=patch_size // 2, **dd
        )
        self.norm = nn.LayerNorm(embed_dim, eps=_EMBED_NORM_EPS, **dd)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        x = self.proj(x.contiguous(memory_format=torch.channels_last))
        return self.norm(map_to_tokens(x)), x.shape[-2], x.shape[-1]


class SpatialReductionAttention(nn.Module):
    """Multi-head self-attention whose keys/values come from a map reduced by a strided conv.

    Tokens (N, h * w, C) -> (N, h * w, C). With ``sr_ratio`` r > 1 the key/value tokens are computed
    from a (floor(h / r), floor(w / r)) map (conv with kernel = stride = r, then LayerNorm), as in
    SegFormer; maps smaller than r in a dimension are zero-padded up to r first, so tiny inputs work.
    ``kv`` projects to 2C channels ordered (key, value), each split into heads as in the official code.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        sr_ratio: int,
        qkv_bias: bool = True,
        attn_drop: float = 0.0,
        proj_drop: float = 0.0,
        **dd: Any,
    ) -> None:
        super().__init__()
        if dim % num_heads != 0:
            raise ValueError(f"dim {dim} must be divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.sr_ratio = sr_ratio
        self.attn_drop = attn_drop
        self.q = nn.Linear(dim, dim, bias=qkv_bias, **dd)
        self.kv = nn.Linear(dim, dim * 2, bias=qkv_bias, **dd)
        self.proj = nn.Linear(dim, dim, **dd)
        self.proj_drop = nn.Dropout(proj_drop)
        if sr_ratio > 1:
            self.sr = nn.Conv2d(dim, dim, kernel_size=sr_ratio, stride=sr_ratio, **dd)
            self.norm = nn.LayerNorm(dim, eps=_EMBED_NORM_EPS, **dd)

    def _reduce(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        """Tokens (N, h * w, C) -> reduced tokens (N, floor(max(h, r) / r) * floor(max(w, r) / r), C)."""
        r = self.sr_ratio
        grid = tokens_to_map(x, h, w)
        if h < r or w < r:
            grid = F.pad(grid, (0, max(r - w, 0), 0, max(r - h, 0)))
        return self.norm(map_to_tokens(self.sr(grid)))

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        n, length, c = x.shape
        head_dim = c // self.num_heads
        q = self.q(x).reshape(n, length, self.num_heads, head_dim).transpose(1, 2)
        source = self._reduce(x, h, w) if self.sr_ratio > 1 else x
        kv = self.kv(source).reshape(n, -1, 2, self.num_heads, head_dim).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(
            q, kv[0], kv[1], dropout_p=self.attn_drop if self.training else 0.0
        )  # default scale head_dim ** -0.5, as SegFormer
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(n, length, c)))


class DWConv(nn.Module):
    """Depthwise 3x3 conv on tokens: (N, h * w, C) -> (N, h * w, C); the conv is ``.dwconv`` (official)."""

    def __init__(self, dim: int, **dd: Any) -> None:
        super().__init__()
        self.dwconv = nn.Conv2d(dim, dim, kernel_size=3, padding=1, groups=dim, **dd)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        return map_to_tokens(self.dwconv(tokens_to_map(x, h, w)))


class MixFFN(nn.Module):
    """Mix-FFN: fc1 -> depthwise 3x3 conv -> GELU -> dropout -> fc2 -> dropout, (N, L, C) -> (N, L, C)."""

    def __init__(self, dim: int, hidden_dim: int, drop: float = 0.0, **dd: Any) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim, **dd)
        self.dwconv = DWConv(hidden_dim, **dd)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim, **dd)
        self.drop = nn.Dropout(drop)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = self.drop(self.act(self.dwconv(self.fc1(x), h, w)))
        return self.drop(self.fc2(x))


class Block(nn.Module):
    """Pre-norm transformer block: x + DropPath(attn(norm1(x))), then x + DropPath(mlp(norm2(x))).

    Tokens (N, h * w, C) -> (N, h * w, C); LayerNorms use eps 1e-6.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        sr_ratio: int,
        mlp_ratio: float = 4.0,
        qkv_bias: bool = True,
        drop: float = 0.0,
        attn_drop: float = 0.0,
        drop_path: float = 0.0,
        **dd: Any,
    ) -> None:
        super().__init__()
        self.norm1 = _BLOCK_NORM(dim, **dd)
        self.attn = SpatialReductionAttention(
            dim, num_heads, sr_ratio, qkv_bias=qkv_bias, attn_drop=attn_drop, proj_drop=drop, **dd
        )
        self.drop_path = DropPath(drop_path) if drop_path > 0.0 else nn.Identity()
        self.norm2 = _BLOCK_NORM(dim, **dd)
        self.mlp = MixFFN(dim, int(dim * mlp_ratio), drop=drop, **dd)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x), h, w))
        return x + self.drop_path(self.mlp(self.norm2(x), h, w))


class MixTransformer(ClassifierEnd, nn.Module):
    """SegFormer's Mix Transformer with timm's model interface.

    Args:
        in_chans: input channels.
        num_classes: classifier outputs (global average pool of stage 4, then ``head``); 0 removes it.
        embed_dims, depths, num_heads, sr_ratios, mlp_ratio: per-stage architecture (see ``MIT_ARCHS``).
        qkv_bias: bias in the q and kv projections.
        drop_rate: dropout after attention/MLP projections and before the classifier.
        attn_drop_rate: attention-probability dropout.
        drop_path_rate: stochastic depth, rising linearly over all blocks from 0 to this value.
        device, dtype: factory arguments for the parameters (e.g. ``device="meta"``).

    Shapes: ``forward`` (N, in_chans, H, W) -> (N, num_classes) logits (or (N, C_4) pooled features when
    num_classes == 0); ``forward_intermediates`` returns stage s as (N, C_s, ceil(H / 2^(s+2)),
    ceil(W / 2^(s+2))), after the stage's LayerNorm, as SegFormer feeds its decode head.
    """

    def __init__(
        self,
        in_chans: int = 3,
        num_classes: int = 1000,
        embed_dims: Sequence[int] = (64, 128, 320, 512),
        depths: Sequence[int] = (3, 4, 6, 3),
        num_heads: Sequence[int] = (1, 2, 5, 8),
        sr_ratios: Sequence[int] = (8, 4, 2, 1),
        mlp_ratio: float = 4.0,
        qkv_bias: bool = True,
        drop_rate: float = 0.0,
        attn_drop_rate: float = 0.0,
        drop_path_rate: float = 0.1,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        dd = {"device": device, "dtype": dtype}
        if not len(embed_dims) == len(depths) == len(num_heads) == len(sr_ratios):
            raise ValueError(
                "embed_dims, depths, num_heads and sr_ratios need one entry per stage, got lengths "
                f"{len(embed_dims)}, {len(depths)}, {len(num_heads)}, {len(sr_ratios)}"
            )
        self.in_chans = in_chans
        self.num_classes = num_classes
        self.num_stages = len(depths)
        self.embed_dims = tuple(embed_dims)
        self.grad_checkpointing = False
        dpr = calculate_drop_path_rates(drop_path_rate, sum(depths))
        self.feature_info: list[dict[str, Any]] = []
        prev_dim, cur = in_chans, 0
        for s in range(self.num_stages):
            first = s == 0
            embed = OverlapPatchEmbed(
                prev_dim, embed_dims[s], patch_size=7 if first else 3, stride=4 if first else 2, **dd
            )
            blocks = nn.ModuleList(
                Block(
                    embed_dims[s],
                    num_heads[s],
                    sr_ratios[s],
                    mlp_ratio=mlp_ratio,
                    qkv_bias=qkv_bias,
                    drop=drop_rate,
                    attn_drop=attn_drop_rate,
                    drop_path=dpr[cur + j],
                    **dd,
                )
                for j in range(depths[s])
            )
            self.add_module(f"patch_embed{s + 1}", embed)
            self.add_module(f"block{s + 1}", blocks)
            self.add_module(f"norm{s + 1}", _BLOCK_NORM(embed_dims[s], **dd))
            self.feature_info.append(dict(num_chs=embed_dims[s], reduction=4 * 2**s, module=f"norm{s + 1}"))
            prev_dim, cur = embed_dims[s], cur + depths[s]

        self.num_features = self.head_hidden_size = embed_dims[-1]
        self.head_drop = nn.Dropout(drop_rate)
        self.head = nn.Linear(self.num_features, num_classes, **dd) if num_classes > 0 else nn.Identity()
        self.apply(init_weights)

    # ----------------------------------------------------------------------------------------------
    # timm model interface
    @torch.jit.ignore
    def no_weight_decay(self) -> set[str]:
        return set()

    @torch.jit.ignore
    def group_matcher(self, coarse: bool = False) -> dict[str, Any]:
        return dict(stem=r"^patch_embed1", blocks=r"^(?:patch_embed|block|norm)(\d+)")

    @torch.jit.ignore
    def set_grad_checkpointing(self, enable: bool = True) -> None:
        self.grad_checkpointing = enable

    def reset_classifier(self, num_classes: int, global_pool: str | None = None) -> None:
        """Replace ``head`` by a fresh Linear(num_features, num_classes) (Identity for 0).

        ``global_pool`` is accepted for timm compatibility; MiT always average-pools stage 4.
        """
        param = next(self.parameters())
        self.num_classes = num_classes
        self.head = (
            nn.Linear(self.num_features, num_classes, device=param.device, dtype=param.dtype)
            if num_classes > 0
            else nn.Identity()
        )
        if num_classes > 0:
            init_weights(self.head)

    def _check_input(self, x: torch.Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != self.in_chans:
            raise ValueError(
                f"MixTransformer expects images of shape (N, {self.in_chans}, H, W), got {tuple(x.shape)}"
            )

    def _stage(self, x: torch.Tensor, s: int) -> torch.Tensor:
        """Stage s (0-based): (N, C_{s-1}, H', W') -> (N, C_s, ceil(H' / stride), ceil(W' / stride))."""
        tokens, h, w = getattr(self, f"patch_embed{s + 1}")(x)
        for blk in getattr(self, f"block{s + 1}"):
            if self.grad_checkpointing and not torch.jit.is_scripting():
                tokens = checkpoint(blk, tokens, h, w)
            else:
                tokens = blk(tokens, h, w)
        return tokens_to_map(getattr(self, f"norm{s + 1}")(tokens), h, w)

    def forward_stage(self, x: torch.Tensor, level: int) -> torch.Tensor:
        """Stage ``level`` (0-based) alone: images or the previous stage's (N, C, H', W') map -> stage map.

        Used stage by stage by the RGB-D encoder, which adds the depth features between stages.
        """
        return self._stage(x, level)

    def forward_intermediates(
        self,
        x: torch.Tensor,
        indices: int | Sequence[int] | None = None,
        norm: bool = False,
        stop_early: bool = False,
        output_fmt: str = "NCHW",
        intermediates_only: bool = False,
    ) -> list[torch.Tensor] | tuple[torch.Tensor, list[torch.Tensor]]:
        """Stage outputs (N, C_s, ceil(H / r_s), ceil(W / r_s)) for the selected stages.

        Args:
            x: images (N, in_chans, H, W).
            indices: stages to return: None all, int n the last n, or a sequence of (negative ok) indices.
            norm: accepted for timm compatibility; every stage output is LayerNorm-ed (SegFormer's design).
            stop_early: stop after the last selected stage.
            output_fmt: only "NCHW".
            intermediates_only: return only the list of intermediates.

        Returns:
            the list of selected stage maps, or (last computed stage map, list) when not
            ``intermediates_only``.
        """
        if output_fmt != "NCHW":
            raise ValueError(f"MixTransformer only supports output_fmt='NCHW', got {output_fmt!r}")
        self._check_input(x)
        take_indices, max_index = feature_take_indices(self.num_stages, indices)
        last = max_index if stop_early or intermediates_only else self.num_stages - 1
        intermediates = []
        for s in range(last + 1):
            x = self._stage(x, s)
            if s in take_indices:
                intermediates.append(x)
        if intermediates_only:
            return intermediates
        return x, intermediates

    def prune_intermediate_layers(
        self,
        indices: int | Sequence[int] = 1,
        prune_norm: bool = False,
        prune_head: bool = True,
    ) -> list[int]:
        """Delete stages after the last selected one (and the classifier); returns the absolute indices.

        ``prune_norm`` is accepted for timm compatibility: stage norms are part of each stage's output
        and are kept.
        """
        take_indices, max_index = feature_take_indices(self.num_stages, indices)
        for s in range(max_index + 1, self.num_stages):
            for name in (f"patch_embed{s + 1}", f"block{s + 1}", f"norm{s + 1}"):
                delattr(self, name)
        if max_index + 1 < self.num_stages:
            self.num_stages = max_index + 1
            self.num_features = self.head_hidden_size = self.embed_dims[max_index]
            self.feature_info = self.feature_info[: self.num_stages]
            prune_head = True
        if prune_head:
            self.reset_classifier(0)
        return take_indices

    def forward_features(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_chans, H, W) -> last stage (N, C_last, ceil(H / 32), ceil(W / 32))."""
        self._check_input(x)
        for s in range(self.num_stages):
            x = self._stage(x, s)
        return x

    def pool(self, x: torch.Tensor) -> torch.Tensor:
        """Last stage (N, C, h, w) -> global average (N, C), the input of ``head_drop`` and ``head``."""
        return x.mean(dim=(-2, -1))


def _create_mit(variant: str, pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    return build_backbone(MixTransformer, MIT_ARCHS, variant, pretrained, **kwargs)


default_cfgs = generate_default_cfgs(
    {
        name: local_weights_cfg(
            pool_size=(7, 7),
            crop_pct=0.9,
            first_conv="patch_embed1.proj",
            fixed_input_size=False,
            license="other",
        )
        for name in MIT_ARCHS
    }
)


@register_model
def mit_b0(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B0: dims 32/64/160/256, depths 2/2/2/2."""
    return _create_mit("mit_b0", pretrained, **kwargs)


@register_model
def mit_b1(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B1: dims 64/128/320/512, depths 2/2/2/2."""
    return _create_mit("mit_b1", pretrained, **kwargs)


@register_model
def mit_b2(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B2: dims 64/128/320/512, depths 3/4/6/3."""
    return _create_mit("mit_b2", pretrained, **kwargs)


@register_model
def mit_b3(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B3: dims 64/128/320/512, depths 3/4/18/3."""
    return _create_mit("mit_b3", pretrained, **kwargs)


@register_model
def mit_b4(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B4: dims 64/128/320/512, depths 3/8/27/3."""
    return _create_mit("mit_b4", pretrained, **kwargs)


@register_model
def mit_b5(pretrained: bool = False, **kwargs: Any) -> MixTransformer:
    """MiT-B5: dims 64/128/320/512, depths 3/6/40/3."""
    return _create_mit("mit_b5", pretrained, **kwargs)
