"""gMLP token mixing after the BiGRU: Table 5 rows 4 (BiGRU + gMLP + Concatenate) and 5 (+ Conv Fusion).

gMLP (Liu et al. 2021, "Pay Attention to MLPs") block on tokens X (n, d)::

    Z = GELU(LayerNorm(X) U)                 U: d -> F   (channel projection)
    Z1, Z2 = split(Z)                        F/2 channels each
    S = Z1 * (W LayerNorm(Z2) + b)           spatial gating unit (SGU); W: n x n token mixing
    Y = X + S V                              V: F/2 -> d

Here the tokens are the Hm x Wm map cells. A dense n x n W would have (250 * 250)^2 = 3.9e9 weights and
would tie the model to one map size, so the token mixing is restricted to local windows: W[p, q] = w[q - p]
for q in the k x k window centred on p (0 outside it and outside the map), one kernel w shared by all
channels as gMLP's W is, and a scalar bias b. That is a single-channel k x k convolution applied to every
channel of LayerNorm(Z2) (zero padding), O(n k^2) per channel, translation-equivariant and valid for any
map size (whole-floor maps included). As in gMLP, w starts at 0 and b at 1, so the gate starts at 1.
The block mixes all cells of the map (never-observed cells hold the zero state, as the decoder sees them).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.bam import BiGRU
from t4m.models.memory.base import SAVED_GATES_MIB
from t4m.models.memory.registry import register_memory

GMLP_WINDOW: int = 7
"""Side k of the gMLP spatial gating's token-mixing window, in cells (the decoder's first conv is 7x7)."""


class SpatialGatingUnit(nn.Module):
    """gMLP's SGU with local token mixing: (B, Hm, Wm, F) -> (B, Hm, Wm, F / 2).

    Args:
        channels: F, even.
        window: odd side k of the token-mixing window.
    """

    def __init__(self, channels: int, window: int = GMLP_WINDOW) -> None:
        super().__init__()
        if channels % 2 or window % 2 == 0:
            raise ValueError(f"channels must be even and window odd, got {channels} and {window}")
        self.norm = nn.LayerNorm(channels // 2)
        self.spatial_weight = nn.Parameter(torch.zeros(window, window))
        self.spatial_bias = nn.Parameter(torch.ones(1))
        self.window = window
        self.head_radius = window // 2  # the token mixing's reach

    def forward(self, z: Tensor) -> Tensor:
        """Gate the first half of ``z`` (B, Hm, Wm, F) by the token-mixed second half."""
        u, v = z.chunk(2, dim=-1)
        v = self.norm(v)
        half = v.shape[-1]
        # One kernel for every channel, run as a depthwise convolution over the channels-last view
        # (B, F/2, Hm, Wm): a fast kernel on CPUs and GPUs alike, where B * F/2 single-channel planes are not.
        kernel = self.spatial_weight.expand(half, 1, self.window, self.window)
        planes = v.permute(0, 3, 1, 2)
        bias = self.spatial_bias.expand(half)
        mixed = F.conv2d(planes, kernel, bias, padding=self.window // 2, groups=half)
        return u * mixed.permute(0, 2, 3, 1)


class GMLPBlock(nn.Module):
    """One gMLP block over the map cells, residual: (B, d, Hm, Wm) -> (B, d, Hm, Wm).

    ``norm`` (LayerNorm d), ``proj_in`` (Linear d -> F), GELU, ``sgu`` (:class:`SpatialGatingUnit`),
    ``proj_out`` (Linear F / 2 -> d), plus the input.

    Args:
        channels: d.
        ffn_channels: F (default 2d, so that the gated half has d channels).
        window: side k of the token-mixing window.
    """

    def __init__(self, channels: int, ffn_channels: int | None = None, window: int = GMLP_WINDOW) -> None:
        super().__init__()
        ffn = 2 * channels if ffn_channels is None else ffn_channels
        self.norm = nn.LayerNorm(channels)
        self.proj_in = nn.Linear(channels, ffn)
        self.sgu = SpatialGatingUnit(ffn, window)
        self.proj_out = nn.Linear(ffn // 2, channels)

    def forward(self, memory: Tensor) -> Tensor:
        """Mix channels and local tokens of ``memory`` (B, d, Hm, Wm)."""
        x = memory.permute(0, 2, 3, 1)
        y = self.proj_out(self.sgu(F.gelu(self.proj_in(self.norm(x)))))
        return (x + y).permute(0, 3, 1, 2)


class BiGRUGMLP(BiGRU):
    """BiGRU (``rnn`` forward, ``rnn_r`` backward), concatenation (2H), a gMLP block (``gmlp``) over it.

    The variants choose :attr:`~t4m.models.memory.bam.BiGRU.fused`: follow the gMLP by BAM's 1x1 conv
    fusion 2H -> H (``fuse``, ``out_channels`` = H) or not (``out_channels`` = 2H).

    Args:
        ffn_channels: gMLP width F (default 4H = 2 x the 2H concatenation).
        window: side k of the gMLP token-mixing window, in cells.
        in_channels, hidden_size, checkpoint, segment_steps, saved_gates_mib: as in
            :class:`~t4m.models.memory.base.AllocentricMemory`.
    """

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        ffn_channels: int | None = None,
        window: int = GMLP_WINDOW,
        checkpoint: bool = False,
        segment_steps: int | None = None,
        saved_gates_mib: float | str = SAVED_GATES_MIB,
    ) -> None:
        self.ffn_channels = ffn_channels  # read by build_head() while the base constructor builds
        self.window = window
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps, saved_gates_mib)

    def build_head(self) -> None:
        """``gmlp`` on the 2H concatenation, then the fusion of :class:`~t4m.models.memory.bam.BiGRU`."""
        self.gmlp = GMLPBlock(2 * self.hidden_size, self.ffn_channels, self.window)
        super().build_head()

    def head(self, memory: Tensor) -> Tensor:
        """gMLP block on (B, 2H, Hm, Wm), then ``fuse`` to (B, H, Hm, Wm) when present."""
        return super().head(self.gmlp(memory))


@register_memory("bigru_gmlp_concat")
class BiGRUGMLPConcatMemory(BiGRUGMLP):
    """Table 5 row 4 "BiGRU + gMLP + Concatenate": BiGRU, concatenation, one gMLP block, no fusion.

    The decoder receives the gMLP output's 2H = 512 channels; ``out_channels`` = 2H. See the module
    docstring for the gMLP block and its local token mixing.
    """


@register_memory("bigru_gmlp_conv")
class BiGRUGMLPConvMemory(BiGRUGMLP):
    """Table 5 row 5 "BiGRU + gMLP + Conv Fusion": BiGRU, concatenation, one gMLP block, 1x1 conv 2H -> H.

    ``out_channels`` = H. See the module docstring for the gMLP block and its local token mixing.
    """

    fused = True
