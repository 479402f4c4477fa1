"""Update rules of the allocentric memories: the fused per-cell step of a GRU stack, an LSTM and "replace".

A rule turns the input-side products ``gi`` of the entries observed at one step (``x W_ih^T + b_ih``, see
:mod:`t4m.models.memory.scan`) and the entries' previous states into their new states. The equations are
PyTorch's (and the published code's, which calls ``nn.GRUCell`` / ``nn.LSTMCell``):

GRU (gate order r, z, n in ``weight_ih`` / ``weight_hh``)::

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h          (computed as lerp(n, h, z))

LSTM (gate order i, f, g, o)::

    i, f, o = sigmoid(.), g = tanh(.)   of  W_i* x + b_i* + W_h* h + b_h*
    c' = f * c + i * g,  h' = o * tanh(c')
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

GRU_INIT_RANGE: float = 0.01
"""Half-width of the uniform initialisation of the recurrent cells' weights and input bias (SMNet)."""

States = tuple[Tensor, ...]
"""The per-entry states of one direction: (n, hidden_size) tensors (one per GRU layer; h and c for LSTM)."""


def _published_init(cell: nn.RNNCellBase) -> nn.RNNCellBase:
    """Weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0, as in the published SMNet/Trans4Map code."""
    with torch.no_grad():
        for param in (cell.weight_ih, cell.weight_hh, cell.bias_ih):
            param.uniform_(-GRU_INIT_RANGE, GRU_INIT_RANGE)
        cell.bias_hh.zero_()
    return cell


def make_gru_cell(input_size: int, hidden_size: int) -> nn.GRUCell:
    """A GRU cell initialised as in SMNet: weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0."""
    return _published_init(nn.GRUCell(input_size, hidden_size, bias=True))


def make_lstm_cell(input_size: int, hidden_size: int) -> nn.LSTMCell:
    """An LSTM cell initialised as in SMNet: weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0."""
    return _published_init(nn.LSTMCell(input_size, hidden_size, bias=True))


def gru_update(gi: Tensor, h: Tensor, weight_hh: Tensor, bias_hh: Tensor) -> Tensor:
    """One fused GRU step (equal to ``nn.GRUCell``) from precomputed input-side products.

    Args:
        gi: (n, 3H) ``x W_ih^T + b_ih``.
        h: (n, H) previous states.
        weight_hh: (3H, H); bias_hh: (3H,).

    Returns:
        (n, H) new states. Autograd keeps h, the r/z gates, ``W_hn h + b_hn`` and n (5H per entry).
    """
    hidden = h.shape[1]
    gh_rz = torch.addmm(bias_hh[: 2 * hidden], h, weight_hh[: 2 * hidden].t())
    gh_n = torch.addmm(bias_hh[2 * hidden :], h, weight_hh[2 * hidden :].t())
    rz = torch.sigmoid(gi[:, : 2 * hidden] + gh_rz)
    n = torch.tanh(gi[:, 2 * hidden :] + rz[:, :hidden] * gh_n)
    return torch.lerp(n, h, rz[:, hidden:])


class GRUStack:
    """L stacked GRU cells per step: layer 1 reads the feature, layer l > 1 reads layer l-1's new state.

    Args:
        cells: the ``nn.GRUCell`` of each layer (layer 1's ``input_size`` = C, the others' = H).
    """

    def __init__(self, cells: Sequence[nn.GRUCell]) -> None:
        self.cells = tuple(cells)
        self.hidden_size = self.cells[0].hidden_size
        self.num_states = len(self.cells)

    @property
    def input_weight(self) -> Tensor:
        """(3H, C) weight of the input-side products computed for all entries at once."""
        return self.cells[0].weight_ih

    @property
    def input_bias(self) -> Tensor:
        """(3H,) bias of the input-side products."""
        return self.cells[0].bias_ih

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """Every tensor the rule's products read (all layers' weights and biases)."""
        return tuple(p for cell in self.cells for p in cell.parameters())

    def step(self, gi: Tensor, states: States) -> States:
        """New states (L tensors (n, H)) of n entries from their ``gi`` (n, 3H) and previous states."""
        new = [gru_update(gi, states[0], self.cells[0].weight_hh, self.cells[0].bias_hh)]
        for cell, h in zip(self.cells[1:], states[1:], strict=True):
            gi_next = torch.addmm(cell.bias_ih, new[-1], cell.weight_ih.t())
            new.append(gru_update(gi_next, h, cell.weight_hh, cell.bias_hh))
        return tuple(new)

    def output(self, states: States) -> Tensor:
        """The memory of a direction: the last layer's state."""
        return states[-1]


class LSTMRule:
    """An ``nn.LSTMCell`` per step; the memory is its hidden state h (the published code's ``state[0]``).

    Args:
        cell: the LSTM cell (``input_size`` = C).
    """

    def __init__(self, cell: nn.LSTMCell) -> None:
        self.cell = cell
        self.hidden_size = cell.hidden_size
        self.num_states = 2

    @property
    def input_weight(self) -> Tensor:
        """(4H, C) weight of the input-side products."""
        return self.cell.weight_ih

    @property
    def input_bias(self) -> Tensor:
        """(4H,) bias of the input-side products."""
        return self.cell.bias_ih

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """Every tensor the rule's products read."""
        return tuple(self.cell.parameters())

    def step(self, gi: Tensor, states: States) -> States:
        """New (h, c), each (n, H), from ``gi`` (n, 4H) and the previous (h, c)."""
        h, c = states
        hidden = self.hidden_size
        gates = gi + torch.addmm(self.cell.bias_hh, h, self.cell.weight_hh.t())
        ifo = torch.sigmoid(torch.cat((gates[:, : 2 * hidden], gates[:, 3 * hidden :]), dim=1))
        g = torch.tanh(gates[:, 2 * hidden : 3 * hidden])
        c_new = ifo[:, hidden : 2 * hidden] * c + ifo[:, :hidden] * g
        return ifo[:, 2 * hidden :] * torch.tanh(c_new), c_new

    def output(self, states: States) -> Tensor:
        """The memory: h."""
        return states[0]


class ReplaceRule:
    """The observed cell's state becomes ``linear(x)``, whatever it was (SMNet's ``replace`` update).

    Args:
        linear: ``nn.Linear(C, H)``.
    """

    def __init__(self, linear: nn.Linear) -> None:
        self.linear = linear
        self.hidden_size = linear.out_features
        self.num_states = 1

    @property
    def input_weight(self) -> Tensor:
        """(H, C) weight of the projection."""
        return self.linear.weight

    @property
    def input_bias(self) -> Tensor:
        """(H,) bias of the projection."""
        return self.linear.bias

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """Every tensor the rule's products read."""
        return tuple(self.linear.parameters())

    def step(self, gi: Tensor, states: States) -> States:
        """The new state is the projected feature ``gi`` (n, H); the previous state is dropped."""
        del states
        return (gi,)

    def output(self, states: States) -> Tensor:
        """The memory: the state."""
        return states[0]


Rule = GRUStack | LSTMRule | ReplaceRule
"""Any update rule: ``input_weight`` / ``input_bias``, ``parameters``, ``num_states``, ``hidden_size``,
``step``, ``output``."""
