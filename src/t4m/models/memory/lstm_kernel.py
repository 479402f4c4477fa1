"""The LSTM family's update rule and hand-written kernel: one ``nn.LSTMCell`` per step.

The equations are PyTorch's (and the published code's, which calls ``nn.LSTMCell``), gate order
i, f, g, o::

    i, f, o = sigmoid(.), g = tanh(.)   of  W_i* x + b_i* + W_h* h + b_h*
    c' = f * c + i * g,  h' = o * tanh(c')
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from t4m.models.memory.kernel import (
    KernelBase,
    affine,
    fast_tanh,
    padded_columns,
    sigmoid_backward,
    tanh_backward,
)
from t4m.models.memory.rules import States, published_init
from t4m.models.memory.workspace import Workspace


def make_lstm_cell(input_size: int, hidden_size: int) -> nn.LSTMCell:
    """An LSTM cell initialised as in SMNet: weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0."""
    return published_init(nn.LSTMCell(input_size, hidden_size, bias=True))


class _LSTMKernel(KernelBase):
    """One ``nn.LSTMCell`` on the observed rows: one (n, 4H) gate matrix, gates i, f, g, o in place."""

    def prepare(self, cell: nn.LSTMCell) -> None:
        """The LSTM's weights (stacked in low precision), both biases summed."""
        self.cell = cell
        self.hidden = cell.hidden_size
        w_in = affine(cell.weight_ih.detach(), cell.bias_ih.detach() + cell.bias_hh.detach())  # (4H, C + 1)
        w_hh = cell.weight_hh.detach()
        gates = 4 * self.hidden
        if self.low:
            self.stack(w_in.t(), (0, gates), w_hh.t(), (0, gates))
            self.grad_shapes = [self.stacked.shape]
        else:
            self.w_in, self.w_hh = w_in.to(self.state_dtype), w_hh.to(self.state_dtype)
            self.w_in_grad = padded_columns(self.w_in)
            self.grad_shapes = [self.w_in.t().shape, self.w_hh.t().shape]  # transposed

    saved_names = ("gates", "c")

    def saved_columns(self) -> int:
        """The (n, 4H) gates and the (n, H) new cell state."""
        return 5 * self.hidden

    def gates(self, x: Tensor, h: Tensor) -> Tensor:
        """(n, 4H) gates ``[i | f | g | o]`` of rows with features ``[x | 1]`` and states h (n, H)."""
        rows, hidden = x.shape[0], self.hidden
        g = self.buffer("gates", rows, 4 * hidden)
        if self.low:
            self.product(g, x, h)
        else:
            torch.mm(x, self.w_in.t(), out=g).addmm_(h, self.w_hh.t())
        g[:, : 2 * hidden].sigmoid_()
        cell_input = g[:, 2 * hidden : 3 * hidden]
        fast_tanh(cell_input, out=cell_input)
        g[:, 3 * hidden :].sigmoid_()
        return g

    def forward(self, x: Tensor, states: States) -> States:
        """New (h, c), each (n, H) (workspace buffers), from features ``[x | 1]`` and the previous (h, c)."""
        h, c = states
        i, f, g, o = self.gates(x, h).split(self.hidden, dim=1)
        c_new = torch.mul(f, c, out=self.buffer("c", x.shape[0], self.hidden)).addcmul_(i, g)
        h_new = fast_tanh(c_new, out=self.buffer("h", x.shape[0], self.hidden)).mul_(o)
        return h_new, c_new

    def backward(
        self, x: Tensor, states: States, grads: Sequence[Tensor], need_x: bool, recompute: bool = True
    ) -> tuple[Tensor | None, tuple[Tensor, Tensor]]:
        """Gradients of ``[x | 1]`` (None unless ``need_x``) and of (h, c) from those of the new (h, c)
        (consumed). ``recompute=False``: the step's gates and new c are in the workspace
        (:meth:`restore_saved`)."""
        h, c = states
        grad_h, grad_c = grads
        rows, hidden = x.shape[0], self.hidden
        if recompute:
            _, c_new = self.forward(x, states)  # recomputed from the step's rows
        else:
            c_new = self.buffer("c", rows, hidden)
            if self.low:
                self.operand(x, h)  # the forward's operand, for the products' gradients
        i, f, g, o = self.buffer("gates", rows, 4 * hidden).split(hidden, dim=1)
        d = self.buffer("grad_gates", rows, 4 * hidden)
        d_i, d_f, d_g, d_o = d.split(hidden, dim=1)
        tanh_c = fast_tanh(c_new, out=self.buffer("tanh_c", rows, hidden))
        sigmoid_backward(torch.mul(grad_h, tanh_c, out=d_o), o, grad_input=d_o)
        grad_c.add_(tanh_backward(grad_h.mul_(o), tanh_c, grad_input=grad_h))  # dL/dc'
        sigmoid_backward(torch.mul(grad_c, g, out=d_i), i, grad_input=d_i)
        tanh_backward(torch.mul(grad_c, i, out=d_g), g, grad_input=d_g)
        sigmoid_backward(torch.mul(grad_c, c, out=d_f), f, grad_input=d_f)
        grad_c_prev = grad_c.mul_(f)
        if self.low:
            grad_x, grad_states = self.product_backward(d, x.shape[1], rows, need_x)
            return grad_x, (self.widened("grad_h", grad_states[:, :hidden]), grad_c_prev)
        grad_w_in, grad_w_hh = self.gradients()
        grad_w_in.addmm_(x.t(), d)
        grad_w_hh.addmm_(h.t(), d)
        grad_h_prev = torch.mm(d, self.w_hh, out=self.buffer("grad_h", rows, hidden))
        grad_x = self.input_gradient(d, self.w_in_grad, x.shape[1]) if need_x else None
        return grad_x, (grad_h_prev, grad_c_prev)

    def parameter_grads(self) -> tuple[Tensor, ...]:
        """Gradients of (weight_ih, weight_hh, bias_ih, bias_hh); zeros when no step ran."""
        grads = self.gradients()
        inputs, hidden = self.cell.input_size, self.hidden
        if self.low:
            (stacked,) = grads
            w_in = stacked[: inputs + 1].t()
            w_hh = stacked[self.feature_cols : self.feature_cols + hidden].t()
        else:
            w_in, w_hh = grads[0].t(), grads[1].t()
        bias = w_in[:, inputs]
        return w_in[:, :inputs].contiguous(), w_hh.contiguous(), bias.clone(), bias.clone()


class LSTMRule:
    """An ``nn.LSTMCell`` per step; the memory is its hidden state h (the published code's ``state[0]``).

    Args:
        cell: the LSTM cell (``input_size`` = C).
    """

    def __init__(self, cell: nn.LSTMCell) -> None:
        self.cell = cell
        self.hidden_size = cell.hidden_size
        self.num_states = 2
        self.skips_zero_states = False  # the kernel takes a previous (h, c) for every row

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """(weight_ih, weight_hh, bias_ih, bias_hh)."""
        return tuple(self.cell.parameters())

    def bind(self, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace) -> _LSTMKernel:
        """The kernel of this cell with products in ``product_dtype`` and states in ``state_dtype``."""
        return _LSTMKernel(self.cell, product_dtype, state_dtype, ws, 0)

    def step(self, x: Tensor, states: Sequence[Tensor]) -> States:
        """The cell's call on features x (n, C) and (h, c) (n, H each): the new (h, c)."""
        return tuple(self.cell(x, (states[0], states[1])))

    def output(self, states: States) -> Tensor:
        """The memory: h."""
        return states[0]
