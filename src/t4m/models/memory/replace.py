"""SMNet's ``replace`` memory update: each observed cell keeps the projection of its latest feature."""

from __future__ import annotations

from torch import nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.cells import ReplaceRule
from t4m.models.memory.registry import register_memory
from t4m.models.memory.scan import Direction


@register_memory("replace")
class ReplaceMemory(AllocentricMemory):
    """The published ``mem_update: replace``: no recurrence, the last observation wins.

    With ``linlayer = nn.Linear(C, H)`` (PyTorch's default initialisation, as published), the memory of a
    cell is ``linlayer(x_t*)`` where t* is the LAST frame that observes the cell and x_t* the feature read at
    its winning pixel in that frame; never-observed cells are zero. (Equivalently: state 0, and at each step
    t every cell observed at t is overwritten with ``linlayer(x_t)``.) Not a Table 5 row.
    ``out_channels`` = H.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of the memory.
        checkpoint: recompute the updates in segments during backward.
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
        self.linlayer = nn.Linear(in_channels, hidden_size)

    def directions(self) -> list[Direction]:
        """One forward direction of overwrites."""
        return [Direction(ReplaceRule(self.linlayer), reverse=False)]
