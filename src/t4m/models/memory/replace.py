"""SMNet's ``replace`` memory update: each observed cell keeps the projection of its latest feature."""

from __future__ import annotations

from torch import nn

from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.registry import register_memory
from t4m.models.memory.replace_kernel import ReplaceRule
from t4m.models.memory.rules import Direction


@register_memory("replace")
class ReplaceMemory(AllocentricMemory):
    """The published ``mem_update: replace``: no recurrence, the last observation wins.

    With ``linlayer = nn.Linear(C, H)`` (PyTorch's default initialisation, as published), the memory of a
    cell is ``linlayer(x_t*)`` where t* is the LAST frame that observes the cell and x_t* the feature read at
    its winning pixel in that frame; never-observed cells are zero. (Equivalently: state 0, and at each step
    t every cell observed at t is overwritten with ``linlayer(x_t)``.) Not a Table 5 row.
    ``out_channels`` = H. With ``checkpoint``, the updates are recomputed in segments during backward.
    """

    def build(self) -> None:
        """``linlayer``: Linear C -> H."""
        self.out_channels = self.hidden_size
        self.linlayer = nn.Linear(self.in_channels, self.hidden_size)

    def directions(self) -> list[Direction]:
        """One forward direction of overwrites."""
        return [Direction(ReplaceRule(self.linlayer), reverse=False)]
