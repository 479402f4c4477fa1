"""Bidirectional GRU memories: Table 5 rows 3 (BiGRU + Concatenate), 6 (BiGRU + 2 GRUCells + Conv Fusion)
and 7 (BiGRU + Conv Fusion = Trans4Map's Bidirectional Allocentric Memory, BAM)."""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import SAVED_GATES_MIB, AllocentricMemory
from t4m.models.memory.gru_kernel import GRUStack, make_gru_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.rules import Direction


class BiGRU(AllocentricMemory):
    """A forward GRU over t = 0..T-1 (``rnn``) and an independent one over t = T-1..0 (``rnn_r``).

    Each direction has its own weights and zero initial state and updates only the cells observed at each
    step; the backward pass is a separate recurrence, not the forward one reversed. With :attr:`layers` = 2
    each direction stacks a second cell (``rnn2`` / ``rnn_r2``) reading the first's new state. The final
    memories are concatenated, forward first: (B, 2H, Hm, Wm), then fused by ``fuse`` when :attr:`fused`.
    The variants choose the class attributes (and :meth:`build_head`); the constructor is
    :class:`~t4m.models.memory.base.AllocentricMemory`'s.
    """

    layers: ClassVar[int] = 1
    """GRU cells stacked per step in each direction (1 or 2)."""

    fused: ClassVar[bool] = False
    """Fuse the 2H concatenation by a 1x1 conv 2H -> ``fused_channels`` with bias (``fuse``)."""

    fused_channels: int | None = None
    """Channels of the fused memory (None: H)."""

    def build(self) -> None:
        """The cells of both directions, then :meth:`build_head`."""
        if self.layers not in (1, 2):
            raise ValueError(f"layers must be 1 or 2, got {self.layers}")
        hidden = self.hidden_size
        self.rnn = make_gru_cell(self.in_channels, hidden)
        self.rnn_r = make_gru_cell(self.in_channels, hidden)
        self.rnn2 = make_gru_cell(hidden, hidden) if self.layers == 2 else None
        self.rnn_r2 = make_gru_cell(hidden, hidden) if self.layers == 2 else None
        self.build_head()

    def build_head(self) -> None:
        """``fuse`` 2H -> ``fused_channels`` when :attr:`fused` (``out_channels`` its width), else 2H out."""
        if not self.fused:
            self.out_channels = 2 * self.hidden_size
            self.fuse = None
            return
        self.out_channels = self.hidden_size if self.fused_channels is None else self.fused_channels
        self.fuse = nn.Conv2d(2 * self.hidden_size, self.out_channels, kernel_size=1, bias=True)

    def directions(self) -> list[Direction]:
        """Forward then backward direction."""
        forward = [self.rnn] if self.rnn2 is None else [self.rnn, self.rnn2]
        backward = [self.rnn_r] if self.rnn_r2 is None else [self.rnn_r, self.rnn_r2]
        return [Direction(GRUStack(forward), reverse=False), Direction(GRUStack(backward), reverse=True)]

    def head(self, memory: Tensor) -> Tensor:
        """1x1 conv fusion (B, 2H, Hm, Wm) -> (B, out_channels, Hm, Wm) when fused, else identity."""
        return memory if self.fuse is None else self.fuse(memory)


@register_memory("bigru_concat")
class BiGRUConcatMemory(BiGRU):
    """Table 5 row 3 "BiGRU + Concatenate": forward and backward GRU, memories concatenated, no fusion.

    The decoder receives the 2H = 512 channels [forward, backward]; ``out_channels`` = 2H.
    """


@register_memory("bigru_2cells_conv")
class BiGRU2CellsConvMemory(BiGRU):
    """Table 5 row 6 "BiGRU + 2 GRUCells + Conv Fusion".

    Each direction stacks two GRU cells per step (``rnn``, ``rnn2`` forward; ``rnn_r``, ``rnn_r2`` backward;
    cell 2 reads cell 1's new state); the two directions' final second-cell states are concatenated (2H)
    and fused by a 1x1 conv 2H -> H with bias (``fuse``). ``out_channels`` = H.
    """

    layers = 2
    fused = True


@register_memory("bam")
class BidirectionalMemory(BiGRU):
    """Table 5 row 7 "BiGRU + Conv Fusion (our BAM)": Trans4Map's Bidirectional Allocentric Memory.

    A GRU over t = 0..T-1 (``rnn``) and an independent GRU over t = T-1..0 (``rnn_r``); their final states
    are concatenated (forward first, 2H channels) and fused by a 1x1 convolution 2H -> out_channels with
    bias (``fuse``) over the whole map. Parameter names match the published checkpoints (``rnn.*``,
    ``rnn_r.*``, ``fuse.*``).

    Args:
        out_channels: channels of the fused memory (default H); the other arguments are
            :class:`~t4m.models.memory.base.AllocentricMemory`'s.
    """

    fused = True

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        out_channels: int | None = None,
        checkpoint: bool = False,
        segment_steps: int | None = None,
        saved_gates_mib: float | str = SAVED_GATES_MIB,
    ) -> None:
        self.fused_channels = out_channels  # read by build_head() while the base constructor builds
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps, saved_gates_mib)
