"""Trans4Map's Bidirectional Allocentric Memory (BAM): forward and backward GRUs fused by a 1x1 conv."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.gru import accumulate, check_map_size, make_gru_cell, to_map
from t4m.models.memory.registry import register_memory
from t4m.models.memory.sampling import gather_observed


@register_memory("bam")
class BidirectionalMemory(nn.Module):
    """BAM: a GRU over t = 0..T-1 (``rnn``) and an independent GRU over t = T-1..0 (``rnn_r``).

    Their final states are concatenated (forward first, 2 * hidden_size channels) and fused by a 1x1
    convolution with bias (``fuse``) applied to the whole map. Parameter names match the published checkpoints
    (``rnn.*``, ``rnn_r.*``, ``fuse.*``).

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels of each direction's state.
        out_channels: channels of the fused memory.
    """

    def __init__(
        self, in_channels: int = EGO_CHANNELS, hidden_size: int = HIDDEN_SIZE, out_channels: int = HIDDEN_SIZE
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.hidden_size = hidden_size
        self.out_channels = out_channels
        self.rnn = make_gru_cell(in_channels, hidden_size)
        self.rnn_r = make_gru_cell(in_channels, hidden_size)
        self.fuse = nn.Conv2d(2 * hidden_size, out_channels, kernel_size=1, bias=True)

    def forward(
        self, features: Tensor, indices: Tensor, image_size: tuple[int, int], map_size: tuple[int, int]
    ) -> Tensor:
        """Accumulate egocentric features in both time directions and fuse them.

        Args:
            features: (B, T, C, h, w) egocentric features.
            indices: (B, T, Hm * Wm) long flat pixel index (v * W + u) of each cell's winning pixel, or -1.
            image_size: (H, W) of the frames the indices refer to, in pixels.
            map_size: (Hm, Wm) in cells.

        Returns:
            (B, out_channels, Hm, Wm) fused memory (never-observed cells get ``fuse`` of the zero state).
        """
        check_map_size(indices, map_size)
        observed = gather_observed(features, indices, image_size)
        batch, steps = indices.shape[:2]
        rows = batch * indices.shape[2]
        forward_state = accumulate(self.rnn, observed, rows, range(steps))
        backward_state = accumulate(self.rnn_r, observed, rows, reversed(range(steps)))
        both = torch.cat((forward_state, backward_state), dim=1)
        return self.fuse(to_map(both, batch, map_size))
