"""Forward-only GRU memories: SMNet's GRU and Table 5 rows 1 (GRU + Conv) and 2 (GRU + 2 GRUCells)."""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor, nn

from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.gru_kernel import GRUStack, make_gru_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.rules import Direction


class ForwardGRU(AllocentricMemory):
    """A forward GRU over t = 0..T-1 (``rnn``, and ``rnn2`` when two cells are stacked), optionally a conv.

    The variants choose :attr:`layers` and :attr:`fused`; the constructor is
    :class:`~t4m.models.memory.base.AllocentricMemory`'s. ``out_channels`` = H.
    """

    layers: ClassVar[int] = 1
    """GRU cells stacked per step (1 or 2); cell 2 reads cell 1's new state."""

    fused: ClassVar[bool] = False
    """Apply a 1x1 convolution H -> H with bias (``fuse``) to the final state."""

    def build(self) -> None:
        """``rnn`` (C -> H), ``rnn2`` (H -> H) when two cells are stacked, ``fuse`` when :attr:`fused`."""
        if self.layers not in (1, 2):
            raise ValueError(f"layers must be 1 or 2, got {self.layers}")
        hidden = self.out_channels = self.hidden_size
        self.rnn = make_gru_cell(self.in_channels, hidden)
        self.rnn2 = make_gru_cell(hidden, hidden) if self.layers == 2 else None
        self.fuse = nn.Conv2d(hidden, hidden, kernel_size=1, bias=True) if self.fused else None

    def directions(self) -> list[Direction]:
        """One forward direction over the stacked cells."""
        cells = [self.rnn] if self.rnn2 is None else [self.rnn, self.rnn2]
        return [Direction(GRUStack(cells), reverse=False)]

    def head(self, memory: Tensor) -> Tensor:
        """``fuse`` (1x1 conv) when present, else identity: (B, H, Hm, Wm) -> (B, H, Hm, Wm)."""
        return memory if self.fuse is None else self.fuse(memory)


@register_memory("gru")
class GRUMemory(ForwardGRU):
    """SMNet's memory (Table 5, first row "GRU (SMNet)"): one ``nn.GRUCell`` (``rnn``) over t = 0..T-1.

    Structure: h_0 = 0; at step t every cell observed at t gets ``h = GRUCell(x_t, h)``; the memory is the
    final h (B, H, Hm, Wm), zero at never-observed cells. ``out_channels`` = H.
    """


@register_memory("gru_conv")
class GRUConvMemory(ForwardGRU):
    """Table 5 row 1 "GRU + Conv": SMNet's forward GRU (``rnn``), then a 1x1 conv H -> H with bias (``fuse``).

    The conv is BAM's fusion conv applied to the single direction's final state, so that the row isolates
    the effect of the extra layer from that of the backward direction. ``out_channels`` = H.
    """

    fused = True


@register_memory("gru_2cells")
class GRU2CellsMemory(ForwardGRU):
    """Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.

    At step t, for every cell observed at t: ``h1 = rnn(x_t, h1)``, then ``h2 = rnn2(h1, h2)`` (cell 2 reads
    cell 1's new state; both states start at zero and update only where observed). The memory is the final
    h2. ``out_channels`` = H.
    """

    layers = 2
