"""Bidirectional GRU memories: Table 5 rows 3 (BiGRU + Concatenate), 6 (BiGRU + 2 GRUCells + Conv Fusion)
and 7 (BiGRU + Conv Fusion = Trans4Map's Bidirectional Allocentric Memory, BAM)."""

from __future__ import annotations

from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.cells import GRUStack, make_gru_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.scan import Direction


class BiGRU(AllocentricMemory):
    """A forward GRU over t = 0..T-1 (``rnn``) and an independent one over t = T-1..0 (``rnn_r``).

    Each direction has its own weights and zero initial state and updates only the cells observed at each
    step; the backward pass is a separate recurrence, not the forward one reversed. With ``layers=2`` each
    direction stacks a second cell (``rnn2`` / ``rnn_r2``) reading the first's new state. The final
    memories are concatenated, forward first: (B, 2H, Hm, Wm). Subclasses choose the head.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of each direction's state.
        layers: GRU cells stacked per step in each direction (1 or 2).
        checkpoint: recompute the recurrence in segments during backward.
        segment_steps: steps per checkpoint segment (default ceil(sqrt(T))).
    """

    def __init__(
        self,
        in_channels: int,
        hidden_size: int,
        layers: int = 1,
        checkpoint: bool = False,
        segment_steps: int | None = None,
    ) -> None:
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps)
        if layers not in (1, 2):
            raise ValueError(f"layers must be 1 or 2, got {layers}")
        self.rnn = make_gru_cell(in_channels, hidden_size)
        self.rnn_r = make_gru_cell(in_channels, hidden_size)
        self.rnn2 = make_gru_cell(hidden_size, hidden_size) if layers == 2 else None
        self.rnn_r2 = make_gru_cell(hidden_size, hidden_size) if layers == 2 else None

    def directions(self) -> list[Direction]:
        """Forward then backward direction."""
        forward = [self.rnn] if self.rnn2 is None else [self.rnn, self.rnn2]
        backward = [self.rnn_r] if self.rnn_r2 is None else [self.rnn_r, self.rnn_r2]
        return [Direction(GRUStack(forward), reverse=False), Direction(GRUStack(backward), reverse=True)]


@register_memory("bigru_concat")
class BiGRUConcatMemory(BiGRU):
    """Table 5 row 3 "BiGRU + Concatenate": forward and backward GRU, memories concatenated, no fusion.

    The decoder receives the 2H = 512 channels [forward, backward]; ``out_channels`` = 2H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of each direction.
        checkpoint: recompute the recurrence in segments during backward.
        segment_steps: steps per checkpoint segment.
    """

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        checkpoint: bool = False,
        segment_steps: int | None = None,
    ) -> None:
        super().__init__(in_channels, hidden_size, 1, checkpoint, segment_steps)
        self.out_channels = 2 * hidden_size


@register_memory("bigru_2cells_conv")
class BiGRU2CellsConvMemory(BiGRU):
    """Table 5 row 6 "BiGRU + 2 GRUCells + Conv Fusion".

    Each direction stacks two GRU cells per step (``rnn``, ``rnn2`` forward; ``rnn_r``, ``rnn_r2`` backward;
    cell 2 reads cell 1's new state); the two directions' final second-cell states are concatenated (2H)
    and fused by a 1x1 conv 2H -> H with bias (``fuse``). ``out_channels`` = H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of every cell and of the fused memory.
        checkpoint: recompute the recurrence in segments during backward.
        segment_steps: steps per checkpoint segment.
    """

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        checkpoint: bool = False,
        segment_steps: int | None = None,
    ) -> None:
        super().__init__(in_channels, hidden_size, 2, checkpoint, segment_steps)
        self.out_channels = hidden_size
        self.fuse = nn.Conv2d(2 * hidden_size, hidden_size, kernel_size=1, bias=True)

    def head(self, memory: Tensor) -> Tensor:
        """1x1 conv fusion (B, 2H, Hm, Wm) -> (B, H, Hm, Wm)."""
        return self.fuse(memory)


@register_memory("bam")
class BidirectionalMemory(BiGRU):
    """Table 5 row 7 "BiGRU + Conv Fusion (our BAM)": Trans4Map's Bidirectional Allocentric Memory.

    A GRU over t = 0..T-1 (``rnn``) and an independent GRU over t = T-1..0 (``rnn_r``); their final states
    are concatenated (forward first, 2H channels) and fused by a 1x1 convolution 2H -> out_channels with
    bias (``fuse``) over the whole map. Parameter names match the published checkpoints (``rnn.*``,
    ``rnn_r.*``, ``fuse.*``).

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of each direction's state.
        out_channels: channels of the fused memory (default H).
        checkpoint: recompute the recurrence in segments during backward.
        segment_steps: steps per checkpoint segment.
    """

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        out_channels: int | None = None,
        checkpoint: bool = False,
        segment_steps: int | None = None,
    ) -> None:
        super().__init__(in_channels, hidden_size, 1, checkpoint, segment_steps)
        self.out_channels = hidden_size if out_channels is None else out_channels
        self.fuse = nn.Conv2d(2 * hidden_size, self.out_channels, kernel_size=1, bias=True)

    def head(self, memory: Tensor) -> Tensor:
        """1x1 conv fusion (B, 2H, Hm, Wm) -> (B, out_channels, Hm, Wm)."""
        return self.fuse(memory)
