"""SMNet's allocentric memory: one forward GRU cell per map cell, updated where the cell is observed."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.registry import register_memory
from t4m.models.memory.sampling import ObservedFeatures, gather_observed

GRU_INIT_RANGE: float = 0.01
"""Half-width of the uniform initialisation of the GRU weights and input bias (SMNet, Trans4Map)."""


def make_gru_cell(input_size: int, hidden_size: int) -> nn.GRUCell:
    """A GRU cell initialised as in SMNet: weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0."""
    cell = nn.GRUCell(input_size, hidden_size, bias=True)
    with torch.no_grad():
        for param in (cell.weight_ih, cell.weight_hh, cell.bias_ih):
            param.uniform_(-GRU_INIT_RANGE, GRU_INIT_RANGE)
        cell.bias_hh.zero_()
    return cell


def accumulate(cell: nn.GRUCell, observed: ObservedFeatures, num_rows: int, order: Iterable[int]) -> Tensor:
    """Run a GRU cell over the frames in ``order``, updating only the map rows observed at each frame.

    Args:
        cell: GRU cell with ``input_size`` = C.
        observed: features (K, C), rows (K,) and per-frame counts of the observed entries.
        num_rows: rows of the flattened map state, B * Hm * Wm.
        order: frame indices in the order they are fed (e.g. ``range(T)`` or ``reversed(range(T))``).

    Returns:
        (num_rows, hidden_size) final state; zero for rows never observed.
    """
    state = observed.values.new_zeros(num_rows, cell.hidden_size)
    values = observed.values.split(observed.counts)
    rows = observed.cells.split(observed.counts)
    for t in order:
        if observed.counts[t] == 0:
            continue
        updated = cell(values[t], state.index_select(0, rows[t]))
        state = state.index_copy(0, rows[t], updated.to(state.dtype))
    return state


def check_map_size(indices: Tensor, map_size: tuple[int, int]) -> None:
    """Raise ValueError unless ``indices`` (B, T, Hm * Wm) has Hm * Wm cells for ``map_size`` (Hm, Wm)."""
    if indices.ndim != 3 or indices.shape[2] != map_size[0] * map_size[1]:
        raise ValueError(
            f"indices must be (B, T, Hm * Wm) = (B, T, {map_size[0] * map_size[1]}) for map_size "
            f"{tuple(map_size)}, got shape {tuple(indices.shape)}"
        )


def to_map(state: Tensor, batch: int, map_size: tuple[int, int]) -> Tensor:
    """Reshape a (B * Hm * Wm, C) state to a (B, C, Hm, Wm) map."""
    return state.view(batch, map_size[0], map_size[1], state.shape[1]).permute(0, 3, 1, 2)


@register_memory("gru")
class GRUMemory(nn.Module):
    """SMNet's memory: a single forward GRU over t = 0..T-1; the final state is the memory.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels of the memory (also ``out_channels``).
    """

    def __init__(self, in_channels: int = EGO_CHANNELS, hidden_size: int = HIDDEN_SIZE) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.hidden_size = hidden_size
        self.out_channels = hidden_size
        self.rnn = make_gru_cell(in_channels, hidden_size)

    def forward(
        self, features: Tensor, indices: Tensor, image_size: tuple[int, int], map_size: tuple[int, int]
    ) -> Tensor:
        """Accumulate egocentric features into the allocentric memory.

        Args:
            features: (B, T, C, h, w) egocentric features.
            indices: (B, T, Hm * Wm) long flat pixel index (v * W + u) of each cell's winning pixel, or -1.
            image_size: (H, W) of the frames the indices refer to, in pixels.
            map_size: (Hm, Wm) in cells.

        Returns:
            (B, hidden_size, Hm, Wm) memory; zero at never-observed cells.
        """
        check_map_size(indices, map_size)
        observed = gather_observed(features, indices, image_size)
        batch, steps = indices.shape[:2]
        state = accumulate(self.rnn, observed, indices.shape[0] * indices.shape[2], range(steps))
        return to_map(state, batch, map_size)
