"""Forward-only GRU memories: SMNet's GRU and Table 5 rows 1 (GRU + Conv) and 2 (GRU + 2 GRUCells)."""

from __future__ import annotations

from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.cells import GRUStack, make_gru_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.scan import Direction


class ForwardGRU(AllocentricMemory):
    """A forward GRU over t = 0..T-1 (``rnn``, and ``rnn2`` when two cells are stacked), optionally a conv.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of the state (and of the memory).
        layers: GRU cells stacked per step (1 or 2); cell 2 reads cell 1's new state.
        conv: apply a 1x1 convolution H -> H with bias (``fuse``) to the final state.
        checkpoint: recompute the recurrence in segments during backward.
        segment_steps: steps per checkpoint segment (default ceil(sqrt(T))).
    """

    def __init__(
        self,
        in_channels: int,
        hidden_size: int,
        layers: int,
        conv: bool,
        checkpoint: bool = False,
        segment_steps: int | None = None,
    ) -> None:
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps)
        if layers not in (1, 2):
            raise ValueError(f"layers must be 1 or 2, got {layers}")
        self.out_channels = hidden_size
        self.rnn = make_gru_cell(in_channels, hidden_size)
        self.rnn2 = make_gru_cell(hidden_size, hidden_size) if layers == 2 else None
        self.fuse = nn.Conv2d(hidden_size, hidden_size, kernel_size=1, bias=True) if conv else None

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

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of the memory.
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
        super().__init__(in_channels, hidden_size, 1, False, checkpoint, segment_steps)


@register_memory("gru_conv")
class GRUConvMemory(ForwardGRU):
    """Table 5 row 1 "GRU + Conv": SMNet's forward GRU (``rnn``), then a 1x1 conv H -> H with bias (``fuse``).

    The conv is BAM's fusion conv applied to the single direction's final state, so that the row isolates
    the effect of the extra layer from that of the backward direction. ``out_channels`` = H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of the memory.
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
        super().__init__(in_channels, hidden_size, 1, True, checkpoint, segment_steps)


@register_memory("gru_2cells")
class GRU2CellsMemory(ForwardGRU):
    """Table 5 row 2 "GRU + 2 GRUCells": two stacked GRU cells per step, forward only.

    At step t, for every cell observed at t: ``h1 = rnn(x_t, h1)``, then ``h2 = rnn2(h1, h2)`` (cell 2 reads
    cell 1's new state; both states start at zero and update only where observed). The memory is the final
    h2. ``out_channels`` = H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of both cells and of the memory.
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
        super().__init__(in_channels, hidden_size, 2, False, checkpoint, segment_steps)
