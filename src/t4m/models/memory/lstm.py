"""SMNet's ``lstm`` memory update: an LSTM cell per map cell, updated where the cell is observed."""

from __future__ import annotations

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.cells import LSTMRule, make_lstm_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.scan import Direction


@register_memory("lstm")
class LSTMMemory(AllocentricMemory):
    """The published ``mem_update: lstm``: one ``nn.LSTMCell`` (``rnn``) over t = 0..T-1.

    (h, c) start at zero; at step t every cell observed at t gets ``(h, c) = LSTMCell(x_t, (h, c))``; the
    memory is the final h (the published ``state[0]``), zero at never-observed cells. Initialised like the
    GRU (weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0). Not a Table 5 row. ``out_channels`` = H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of h and c.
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
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps)
        self.out_channels = hidden_size
        self.rnn = make_lstm_cell(in_channels, hidden_size)

    def directions(self) -> list[Direction]:
        """One forward LSTM direction."""
        return [Direction(LSTMRule(self.rnn), reverse=False)]
