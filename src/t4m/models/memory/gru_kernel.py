"""The GRU family's update rule and hand-written kernel: L stacked ``nn.GRUCell`` per step.

The equations are PyTorch's (and the published code's, which calls ``nn.GRUCell``), gate order r, z, n in
``weight_ih`` / ``weight_hh``::

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h          (computed as lerp(n, h, z))

Rows observed for the first time (zero previous state, :mod:`t4m.models.memory.kernel`) skip the
hidden-side GEMMs, the larger part of a step (H = 256 against C = 64 inputs): they run on m rows.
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


def make_gru_cell(input_size: int, hidden_size: int) -> nn.GRUCell:
    """A GRU cell initialised as in SMNet: weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0."""
    return published_init(nn.GRUCell(input_size, hidden_size, bias=True))


class _GRULayerKernel(KernelBase):
    """One ``nn.GRUCell`` on the observed rows; the gates' pre-activations are laid out (n, 4H) as
    ``[n (input side) | r | z | n (hidden side)]``: W_in x + b_in, W_ir x + b_ir + W_hr h + b_hr, ...,
    W_hn h + b_hn. The features feed the first 3H columns and the states the last 3H, each a contiguous
    block: full precision runs one GEMM of x and one of h (added into the r and z columns); low precision
    the three pieces of :meth:`~t4m.models.memory.kernel.KernelBase.product` (n from x, r and z from
    ``[x | 1 | 0 | h]``, W_hn h from h), with b_hn added in the states' dtype."""

    def prepare(self, cell: nn.GRUCell) -> None:
        """The GRU's weights (stacked in low precision) with the biases: ``[r, z]`` biases summed."""
        self.cell = cell
        hidden = self.hidden = cell.hidden_size
        w_ih, w_hh = cell.weight_ih.detach(), cell.weight_hh.detach()  # gates r, z, n
        b_ih, b_hh = cell.bias_ih.detach(), cell.bias_hh.detach()
        bias = torch.cat((b_ih[: 2 * hidden] + b_hh[: 2 * hidden], b_ih[2 * hidden :]))
        w_in = _input_order(affine(w_ih, bias), hidden)  # (3H, C + 1), gates n, r, z
        self.b_hn = b_hh[2 * hidden :].to(self.state_dtype)
        if self.low:
            self.stack(w_in.t(), (0, 3 * hidden), w_hh.t(), (hidden, 4 * hidden))
            self.grad_shapes = [self.stacked.shape, self.b_hn.shape]
        else:
            self.w_in = w_in.to(self.state_dtype)
            self.w_in_grad = padded_columns(self.w_in)
            self.w_hh = w_hh.to(self.state_dtype)
            self.grad_shapes = [self.w_in.t().shape, self.w_hh.t().shape, self.b_hn.shape]  # transposed

    saved_names = ("gates",)

    def saved_columns(self) -> int:
        """The (n, 4H) gates."""
        return 4 * self.hidden

    def gates(self, x: Tensor, h: Tensor) -> Tensor:
        """(n, 4H) activations ``[n | r | z | W_hn h + b_hn]`` of rows with features ``[x | 1]`` (n rows) and
        states h (the first m rows; the others' are zero)."""
        rows, hidden, kept = x.shape[0], self.hidden, h.shape[0]
        g = self.buffer("gates", rows, 4 * hidden)
        if self.low:
            self.product(g, x, h)
            g[:, 3 * hidden :].add_(self.b_hn)
        else:
            torch.mm(x, self.w_in.t(), out=g[:, : 3 * hidden])
            g[:, 3 * hidden :].copy_(self.b_hn.expand(rows, hidden))
            g[:kept, hidden:].addmm_(h, self.w_hh.t())
        rz = g[:, hidden : 3 * hidden].sigmoid_()
        n = g[:, :hidden].addcmul_(rz[:, :hidden], g[:, 3 * hidden :])
        fast_tanh(n, out=n)
        return g

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        """New states (n, H) (a workspace buffer) of rows with features ``[x | 1]`` (n rows) and states h
        (m, H): the last n - m rows' states are zero, their new states ``(1 - z) n``."""
        g, hidden, kept = self.gates(x, h), self.hidden, h.shape[0]
        n, z = g[:, :hidden], g[:, 2 * hidden : 3 * hidden]
        new = self.buffer("new", x.shape[0], hidden)
        torch.lerp(n[:kept], h, z[:kept], out=new[:kept])
        torch.addcmul(n[kept:], z[kept:], n[kept:], value=-1, out=new[kept:])
        return new

    def backward(
        self, x: Tensor, h: Tensor, grad: Tensor, need_x: bool, recompute: bool = True
    ) -> tuple[Tensor | None, Tensor]:
        """Gradients of ``[x | 1]`` (n rows, products' dtype; None unless ``need_x``) and of h (m rows, a
        workspace buffer) from the gradient (n, H) of the new states (consumed); the parameters' gradients go
        to :attr:`grads`. ``recompute=False``: the step's forward gates are in the workspace
        (:meth:`restore_saved`)."""
        rows, hidden, kept, width = x.shape[0], self.hidden, h.shape[0], x.shape[1]
        if recompute:
            g = self.gates(x, h)  # recomputed from the step's rows
        else:
            g = self.buffer("gates", rows, 4 * hidden)
            if self.low:
                self.operand(x, h)  # the forward's operand, for the products' gradients
        n, r, z, hn = g.split(hidden, dim=1)
        d = self.buffer("grad_gates", rows, 4 * hidden)  # gradients of the pre-activations, same layout
        d_n, d_r, d_z, d_hn = d.split(hidden, dim=1)
        grad_h = self.buffer("grad_h", rows, hidden)
        torch.sub(h, n[:kept], out=grad_h[:kept])
        torch.neg(n[kept:], out=grad_h[kept:])  # h - n where h = 0
        sigmoid_backward(grad_h.mul_(grad), z, grad_input=d_z)
        torch.mul(grad, z, out=grad_h)  # along h' = n + z (h - n)
        tanh_backward(grad.sub_(grad_h), n, grad_input=d_n)
        torch.mul(d_n, r, out=d_hn)
        sigmoid_backward(hn.mul_(d_n), r, grad_input=d_r)
        grad_h = grad_h[:kept]
        self.gradients()[-1].add_(d_hn.sum(0))  # b_hn's
        if self.low:
            grad_x, grad_states = self.product_backward(d, width, kept, need_x)
            grad_h.add_(self.widened("grad_h_wide", grad_states[:, :hidden]))
            return grad_x, grad_h
        grad_w_in, grad_w_hh, _ = self.gradients()  # transposed: (C + 1, 3H), (H, 3H)
        grad_w_in.addmm_(x.t(), d[:, : 3 * hidden])
        grad_w_hh.addmm_(h.t(), d[:kept, hidden:])
        grad_h.addmm_(d[:kept, hidden:], self.w_hh)
        if not need_x:
            return None, grad_h
        return self.input_gradient(d[:, : 3 * hidden], self.w_in_grad, width), grad_h

    def parameter_grads(self) -> tuple[Tensor, ...]:
        """Gradients of (weight_ih, weight_hh, bias_ih, bias_hh); zeros when no step ran (every parameter
        gets a gradient, as DDP's reducer expects of each one in every step)."""
        grads = self.gradients()
        hidden, inputs = self.hidden, self.cell.input_size
        if self.low:
            stacked, b_hn = grads
            w_in = stacked[: inputs + 1, : 3 * hidden].t()
            w_hh = stacked[self.feature_cols : self.feature_cols + hidden, hidden:].t()
        else:
            w_in, w_hh, b_hn = grads[0].t(), grads[1].t(), grads[2]
        w_in = _input_order(w_in, hidden, inverse=True)  # gates r, z, n
        b_ih = w_in[:, inputs]
        return (
            w_in[:, :inputs].contiguous(),
            w_hh.contiguous(),
            b_ih.clone(),
            torch.cat((b_ih[: 2 * hidden], b_hn)),
        )


def _input_order(rows: Tensor, hidden: int, inverse: bool = False) -> Tensor:
    """The (3H, ...) rows of a GRU's input-side gates r, z, n reordered to n, r, z (``inverse``: back)."""
    first = 2 * hidden if not inverse else hidden
    return torch.cat((rows[first:], rows[:first]))


class _GRUStackKernel:
    """L stacked GRU layers: layer 1 reads the features, layer l > 1 the new state of layer l - 1."""

    def __init__(self, layers: Sequence[_GRULayerKernel]) -> None:
        self.layers = tuple(layers)

    def _input(self, layer: int, new: Tensor) -> Tensor:
        """``[h' | 1]`` of layer ``layer - 1``'s new states h', the input of layer ``layer`` (workspace)."""
        out = self.layers[layer].buffer("input", new.shape[0], new.shape[1] + 1)
        out[:, :-1].copy_(new)
        out[:, -1].fill_(1.0)
        return out

    def forward(self, x: Tensor, states: States) -> States:
        """New states (L tensors (n, H), workspace buffers) of rows with features ``[x | 1]`` (n, C + 1)."""
        new = []
        for layer, (kernel, h) in enumerate(zip(self.layers, states, strict=True)):
            new.append(kernel.forward(x if not new else self._input(layer, new[-1]), h))
        return tuple(new)

    def saved_columns(self) -> int:
        """Every layer's gates and the upper layers' inputs ``[h' | 1]``, per row."""
        upper = sum(kernel.cell.input_size + 1 for kernel in self.layers[1:])
        return sum(kernel.saved_columns() for kernel in self.layers) + upper

    def save(self) -> tuple[Tensor, ...]:
        """The last forward step's gates of every layer, then the upper layers' inputs (workspace buffers)."""
        gates = [b for kernel in self.layers for b in kernel.save()]
        return (*gates, *(b for kernel in self.layers[1:] for b in kernel.release("input")))

    def restore_saved(self, buffers: Sequence[Tensor]) -> None:
        """Put a step's :meth:`save` back into the workspace."""
        layers = len(self.layers)
        for kernel, gates in zip(self.layers, buffers[:layers], strict=True):
            kernel.restore_saved((gates,))
        for kernel, upper_input in zip(self.layers[1:], buffers[layers:], strict=True):
            kernel.restore(("input",), (upper_input,))

    def backward(
        self, x: Tensor, states: States, grads: Sequence[Tensor], need_x: bool, recompute: bool = True
    ) -> tuple[Tensor | None, tuple[Tensor | None, ...]]:
        """Gradients of ``[x | 1]`` (None unless ``need_x``) and of the previous states from those of the new
        ones (consumed). ``recompute=False``: the step's :meth:`save` is in the workspace."""
        inputs = [x]
        for layer, (kernel, h) in enumerate(zip(self.layers[:-1], states[:-1], strict=True)):
            if recompute:  # the upper layers' inputs
                inputs.append(self._input(layer + 1, kernel.forward(inputs[-1], h)))
            else:
                upper = self.layers[layer + 1]
                inputs.append(upper.buffer("input", x.shape[0], upper.cell.input_size + 1))
        grad_states: list[Tensor | None] = [None] * len(self.layers)
        grad_x = None
        for layer in reversed(range(len(self.layers))):
            kernel = self.layers[layer]
            grad_x, grad_states[layer] = kernel.backward(
                inputs[layer], states[layer], grads[layer], need_x or layer > 0, recompute
            )
            if layer > 0:
                grad_x = grad_x[:, :-1]  # the ones column's gradient is dropped
                grads[layer - 1].add_(kernel.widened("grad_x_wide", grad_x) if kernel.low else grad_x)
        return grad_x, tuple(grad_states)

    def parameter_grads(self) -> tuple[Tensor, ...]:
        """Every layer's (weight_ih, weight_hh, bias_ih, bias_hh) gradients, layer 1 first."""
        return tuple(g for kernel in self.layers for g in kernel.parameter_grads())


class GRUStack:
    """L stacked GRU cells per step: layer 1 reads the feature, layer l > 1 reads layer l-1's new state.

    Args:
        cells: the ``nn.GRUCell`` of each layer (layer 1's ``input_size`` = C, the others' = H).
    """

    def __init__(self, cells: Sequence[nn.GRUCell]) -> None:
        self.cells = tuple(cells)
        self.hidden_size = self.cells[0].hidden_size
        self.num_states = len(self.cells)
        self.skips_zero_states = True

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """Every layer's (weight_ih, weight_hh, bias_ih, bias_hh), layer 1 first."""
        return tuple(p for cell in self.cells for p in cell.parameters())

    def bind(self, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace) -> _GRUStackKernel:
        """The kernel of this stack with products in ``product_dtype`` and states in ``state_dtype``."""
        return _GRUStackKernel(
            [_GRULayerKernel(cell, product_dtype, state_dtype, ws, k) for k, cell in enumerate(self.cells)]
        )

    def step(self, x: Tensor, states: Sequence[Tensor]) -> States:
        """The cells' calls on features x (n, C) and the layers' states (n, H): each layer's new state."""
        new, inputs = [], x
        for cell, h in zip(self.cells, states, strict=True):
            inputs = cell(inputs, h)
            new.append(inputs)
        return tuple(new)

    def output(self, states: States) -> Tensor:
        """The memory of a direction: the last layer's state."""
        return states[-1]
