"""SMNet's ``lstm`` memory update: an LSTM cell per map cell, updated where the cell is observed."""

from __future__ import annotations

from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.lstm_kernel import LSTMRule, make_lstm_cell
from t4m.models.memory.registry import register_memory
from t4m.models.memory.rules import Direction


@register_memory("lstm")
class LSTMMemory(AllocentricMemory):
    """The published ``mem_update: lstm``: one ``nn.LSTMCell`` (``rnn``) over t = 0..T-1.

    (h, c) start at zero; at step t every cell observed at t gets ``(h, c) = LSTMCell(x_t, (h, c))``; the
    memory is the final h (the published ``state[0]``), zero at never-observed cells. Initialised like the
    GRU (weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0). Not a Table 5 row. ``out_channels`` = H
    (the channels of h and c).
    """

    def build(self) -> None:
        """``rnn``: LSTM cell C -> H."""
        self.out_channels = self.hidden_size
        self.rnn = make_lstm_cell(self.in_channels, self.hidden_size)

    def directions(self) -> list[Direction]:
        """One forward LSTM direction."""
        return [Direction(LSTMRule(self.rnn), reverse=False)]
