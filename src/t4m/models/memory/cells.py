"""Update rules of the allocentric memories: a GRU stack, an LSTM and "replace", with hand-derived backward.

A rule updates the n map rows observed at one step from their features x (n, C) and previous states. The
equations are PyTorch's (and the published code's, which calls ``nn.GRUCell`` / ``nn.LSTMCell``):

GRU (gate order r, z, n in ``weight_ih`` / ``weight_hh``)::

    r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
    z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
    h' = (1 - z) * n + z * h          (computed as lerp(n, h, z))

LSTM (gate order i, f, g, o)::

    i, f, o = sigmoid(.), g = tanh(.)   of  W_i* x + b_i* + W_h* h + b_h*
    c' = f * c + i * g,  h' = o * tanh(c')

``rule.bind(product_dtype, state_dtype, workspace)`` gives a kernel with ``forward`` (new states of the rows)
and ``backward`` (gradients of the rows' features and previous states, the parameters' gradients summed over
the steps in ``parameter_grads``), written out by hand: a step recomputes its gates from the previous rows
and the features and runs each product once, with no autograd graph (whose slicing backward zero-fills
full-size tensors at every step). A scan may instead keep the gates of a step's forward for its backward
(``kernel.save()``, within a memory budget): ``backward(..., recompute=False)`` then skips recomputing,
with the same values to the bit.

Rows whose previous state is zero (cells observed for the first time, from a zero initial state) skip the
hidden-side products: a kernel of a rule with ``skips_zero_states`` takes the n rows' features and only the
first m <= n rows' previous states, the last n - m rows' states being zero. Their hidden-side products are
``0 @ W_hh^T = 0`` (and add nothing to the weights' gradients), so only the biases remain; the GRU's
hidden-side GEMMs, the larger part of a step (H = 256 against C = 64 inputs), then run on m rows.

Precision: the matrix products run in ``product_dtype`` (the autocast dtype under mixed precision: bf16 or
fp16 operands, float32 accumulation inside the GEMM) and their results are added up in ``state_dtype``; the
biases, gate nonlinearities, state updates and parameter gradients stay in ``state_dtype`` (float32, or
float64 for float64 models).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

GRU_INIT_RANGE: float = 0.01
"""Half-width of the uniform initialisation of the recurrent cells' weights and input bias (SMNet)."""

States = tuple[Tensor, ...]
"""The per-entry states of one direction: (n, hidden_size) tensors (one per GRU layer; h and c for LSTM)."""

_sigmoid_backward = torch.ops.aten.sigmoid_backward.grad_input  # grad * y * (1 - y), written into grad_input
_tanh_backward = torch.ops.aten.tanh_backward.grad_input  # grad * (1 - y^2), written into grad_input


def _tanh(x: Tensor, out: Tensor) -> Tensor:
    """``out`` = tanh(x) (``out`` may be ``x``). On the CPU as 2 sigmoid(2x) - 1: PyTorch's vectorised CPU
    sigmoid is several times faster than its tanh, at an absolute error of at most 2e-7 in float32 (tanh's:
    3e-8); elsewhere ``torch.tanh``."""
    if x.device.type != "cpu":
        return torch.tanh(x, out=out)
    return torch.mul(x, 2.0, out=out).sigmoid_().mul_(2.0).sub_(1.0)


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


class Workspace:
    """Scratch matrices of up to ``rows`` rows, reused by every step of a recurrence.

    A freshly allocated CPU tensor of tens of MB is mapped page by page on first touch (about as long as a
    GEMM of that size takes), and the CPU allocator returns such tensors to the system when they are freed;
    the steps therefore slice the same buffers (n_t <= rows). On CUDA this only saves allocator calls.

    Args:
        rows: the most rows any step needs.
        device: where the buffers live.
        pad_rows: whether the low-precision products run on padded row counts (:func:`padded_rows`; the
            buffers then hold :func:`row_capacity` rows).
    """

    def __init__(self, rows: int, device: torch.device, pad_rows: bool = False) -> None:
        self.rows = row_capacity(rows) if pad_rows else rows
        self.device = device
        self.pad_rows = pad_rows
        self._buffers: dict[tuple[object, ...], Tensor] = {}

    def take(self, key: tuple[object, ...], rows: int, cols: int, dtype: torch.dtype) -> Tensor:
        """A (rows, cols) view of the buffer named ``key``; its contents are whatever was last written."""
        buffer = self._buffers.get(key)
        if buffer is None or buffer.shape[1] != cols or buffer.dtype != dtype or buffer.shape[0] < rows:
            buffer = torch.empty(max(rows, self.rows), cols, dtype=dtype, device=self.device)
            self._buffers[key] = buffer
        return buffer[:rows]

    def release(self, key: tuple[object, ...]) -> Tensor:
        """Take the whole buffer named ``key`` out of the workspace, contents intact (the next :meth:`take`
        of ``key`` allocates a new one)."""
        return self._buffers.pop(key)

    def put(self, key: tuple[object, ...], buffer: Tensor) -> None:
        """Make ``buffer`` (one :meth:`release` gave, of any workspace) the buffer named ``key``."""
        self._buffers[key] = buffer


OPERAND_ALIGN = 32
"""Columns of the low-precision operand ``[x | 1 | h | 0]`` are padded to a multiple of this (bf16 GEMM
tiles on AMX / tensor cores work on blocks of 16 or 32)."""

GRAD_X_ALIGN = 8
"""The full-precision product of the features' gradient runs on output columns padded to a multiple of this
(``[x | 1]``'s C + 1 columns, zero weights beyond them): on the CPU a float32 GEMM with a ragged output width
such as 65 runs markedly slower than one padded to 72, more than the padded columns' extra work."""

ROW_STEP_BITS = 3
"""Low-precision GEMMs run on row counts rounded up to one of ``2**ROW_STEP_BITS`` values per power of two."""

MIN_ROW_STEP = 16
"""The finest row step of :func:`padded_rows` (row counts below 128)."""


def padded_rows(rows: int) -> int:
    """``rows`` rounded up to a multiple of ``2**(floor(log2 rows) - 3)`` (at least :data:`MIN_ROW_STEP`):
    fewer than 12.5 % (or 16) extra rows and at most 8 distinct counts per power of two.

    Why: on the CPU, oneDNN builds a GEMM primitive per operand shape and caches up to 1024 of them (each
    with its scratch memory); the memory's row counts change with every step, so unpadded low-precision
    products fill that cache with shapes met once, and its scratch memory with them (float32 GEMMs do not go
    through it), while padded ones reuse a few hundred."""
    if rows == 0:
        return 0
    step = max(MIN_ROW_STEP, 1 << max(rows.bit_length() - 1 - ROW_STEP_BITS, 0))
    return -(-rows // step) * step


def row_capacity(rows: int) -> int:
    """Rows a workspace needs for steps of up to ``rows`` rows in two padded segments (:func:`padded_rows`
    of the rows with a previous state and of the others)."""
    return rows + (rows >> ROW_STEP_BITS) + 2 * MIN_ROW_STEP


def with_ones(x: Tensor) -> Tensor:
    """``[x | 1]`` (n, C + 1): the features as the kernels take them (the ones column adds the biases in the
    input-side GEMM, and their gradients come out of the weight-gradient GEMM)."""
    return torch.cat((x, x.new_ones(x.shape[0], 1)), dim=1)


def _affine(weight: Tensor, bias: Tensor) -> Tensor:
    """(G, C + 1) ``[weight | bias]``, the weights of ``[x | 1]``."""
    return torch.cat((weight, bias[:, None]), dim=1)


class _Kernel:
    """What every bound rule shares: its dtypes, the workspace, a key prefix for its buffers and the
    parameter gradients it sums over the steps.

    The features x come with a ones column, ``[x | 1]`` (:func:`with_ones`), and the input-side weights with
    the bias column, so that one GEMM gives ``x W^T + b``. With products in the states' dtype (float32 /
    float64) the GEMMs take the features and states as they are. With low-precision products (bf16 / fp16)
    the features and previous states are copied side by side into one operand ``[x | 1 | 0 | h | 0]`` of
    that dtype (each block padded to :data:`OPERAND_ALIGN` columns) and multiplied by the stacked weights
    ``[W_ih^T; b; 0; W_hh^T; 0]`` (:meth:`stack`): the features feed one span of the G output columns, the
    states another, and each piece of the outputs is one GEMM over the operand blocks that feed it (float32
    accumulation inside), so no product of a zero block runs; the results are converted to the states'
    dtype. (Every elementwise op here takes operands of one dtype: on the CPU an op mixing dtypes makes
    converted copies first.)
    """

    def __init__(
        self, module: nn.Module, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace, key: int
    ) -> None:
        self.dtype = product_dtype
        self.state_dtype = state_dtype
        self.low = product_dtype != state_dtype
        self.ws = ws
        self.key = key
        self.grads: list[Tensor] | None = None
        self.grad_shapes: list[torch.Size] = []  # of the gradients summed over the steps (set by prepare)
        self.stacked: Tensor | None = None  # low precision: the (width, G) weights of the operand
        self.feature_cols = 0  # low precision: operand columns of the features (padded)
        self.feature_span = slice(0, 0)  # low precision: the output columns the features feed
        self.pieces: list[tuple[slice, slice]] = []  # (output columns, operand rows) of each forward GEMM
        self.blocks: list[tuple[slice, slice]] = []  # (operand rows, output columns) of each operand block
        self.prepare(module)

    def prepare(self, module: nn.Module) -> None:
        """Read the module's weights in the dtypes the steps use (the products', or the states'), and set
        :attr:`grad_shapes`."""
        raise NotImplementedError

    def buffer(self, name: str, rows: int, cols: int, low: bool = False) -> Tensor:
        """A workspace matrix in the states' dtype (``low``: in the products' dtype)."""
        return self.ws.take((self.key, name), rows, cols, self.dtype if low else self.state_dtype)

    def release(self, *names: str) -> tuple[Tensor, ...]:
        """This kernel's whole workspace buffers ``names``, taken out of the workspace
        (:meth:`Workspace.release`)."""
        return tuple(self.ws.release((self.key, name)) for name in names)

    def restore(self, names: Sequence[str], buffers: Sequence[Tensor]) -> None:
        """Put released ``buffers`` back as this kernel's workspace buffers ``names``."""
        for name, buffer in zip(names, buffers, strict=True):
            self.ws.put((self.key, name), buffer)

    saved_names: tuple[str, ...] = ()
    """The workspace buffers of a forward step that its backward would otherwise recompute."""

    def saved_columns(self) -> int:
        """Columns (states' dtype) per workspace row of the buffers :meth:`save` keeps."""
        return 0

    def save(self) -> tuple[Tensor, ...]:
        """The last forward step's :attr:`saved_names` buffers, taken out of the workspace for that step's
        backward (:meth:`restore_saved`)."""
        return self.release(*self.saved_names)

    def restore_saved(self, buffers: Sequence[Tensor]) -> None:
        """Put a step's :meth:`save` back into the workspace: its ``backward(..., recompute=False)`` then
        reads them instead of recomputing them, and the next steps reuse them as scratch."""
        self.restore(self.saved_names, buffers)

    def stack(
        self, features: Tensor, feature_span: tuple[int, int], states: Tensor | None = None,
        state_span: tuple[int, int] = (0, 0),
    ) -> None:  # fmt: skip
        """Set :attr:`stacked` (low precision) from the transposed weights of the features ``[x | 1]``
        (C + 1, columns of ``feature_span``) and of the states (H, columns of ``state_span``), and the GEMMs
        the products and their gradients run (:attr:`pieces`, :attr:`blocks`). The two spans must overlap or
        touch (a GRU's: [0, 3H) and [H, 4H)); the features' and states' blocks each end in zero rows up to a
        multiple of :data:`OPERAND_ALIGN`."""
        align = _aligned(features.shape[0])
        rows = align if states is None else align + _aligned(states.shape[0])
        stacked = features.new_zeros(rows, max(feature_span[1], state_span[1]))
        stacked[: features.shape[0], slice(*feature_span)] = features
        blocks = [(slice(0, align), slice(*feature_span))]
        if states is not None:
            stacked[align : align + states.shape[0], slice(*state_span)] = states
            blocks.append((slice(align, rows), slice(*state_span)))
        if states is not None and feature_span == state_span:  # the whole operand feeds every column
            blocks = [(slice(0, rows), slice(*feature_span))]
        self.stacked = stacked.to(self.dtype)
        self.feature_cols, self.feature_span, self.blocks = align, slice(*feature_span), blocks
        edges = sorted({edge for _, cols in blocks for edge in (cols.start, cols.stop)})
        self.pieces = []
        for lo, hi in itertools.pairwise(edges):  # the blocks feeding [lo, hi) are adjacent operand rows
            fed = [inputs for inputs, cols in blocks if cols.start <= lo and hi <= cols.stop]
            self.pieces.append((slice(lo, hi), slice(fed[0].start, fed[-1].stop)))

    def segments(self, rows: int, kept: int) -> tuple[int, int]:
        """Operand rows of the two segments of a low-precision step of ``rows`` rows, the first ``kept`` of
        them with a previous state: (:func:`padded_rows` of kept, of rows - kept) when the workspace pads
        rows, else (kept, rows - kept)."""
        if not self.ws.pad_rows:
            return kept, rows - kept
        return padded_rows(kept), padded_rows(rows - kept)

    def operand(self, x: Tensor, *states: Tensor) -> Tensor:
        """``[x | 1 | 0 | h | 0]`` in the products' dtype, in two segments of padded rows (:meth:`segments`):
        the m rows with previous states (m rows each) from row 0, the n - m others from row
        ``padded_rows(m)`` (only their feature columns are written: :meth:`product` reads only those), every
        padding row and column zero. ``x``: features ``[x | 1]`` (n rows)."""
        rows, width, kept = x.shape[0], x.shape[1], _rows_with_state(x, states)
        first, second = self.segments(rows, kept)
        out = self.buffer("operand", first + second, self.stacked.shape[0], low=True)
        out[:kept, :width].copy_(x[:kept])
        out[:kept, width : self.feature_cols].zero_()
        start = self.feature_cols
        for state in states:
            out[:kept, start : start + state.shape[1]].copy_(state)
            start += state.shape[1]
        out[:kept, start:].zero_()
        out[kept:first].zero_()
        if second:
            fresh = out[first:, : self.feature_cols]
            fresh[: rows - kept, :width].copy_(x[kept:])
            fresh[: rows - kept, width:].zero_()
            fresh[rows - kept :].zero_()
        return out

    def product(self, out: Tensor, x: Tensor, *states: Tensor) -> Tensor:
        """``out`` (n, G) = the operand ``[x | 1 | 0 | h | 0]`` (:meth:`operand`) times :attr:`stacked`: one
        low-precision GEMM per piece of :attr:`pieces` for the m rows with states, one over the feature
        columns for the n - m others (whose columns outside the features' span are set to zero), converted
        to the states' dtype."""
        rows, kept = x.shape[0], _rows_with_state(x, states)
        first, second = self.segments(rows, kept)
        product = self.buffer("product", first + second, out.shape[1], low=True)
        operand = self.operand(x, *states)
        if first:
            for cols, inputs in self.pieces:
                torch.mm(operand[:first, inputs], self.stacked[inputs, cols], out=product[:first, cols])
        out[:kept].copy_(product[:kept])
        if rows > kept:
            span, fresh = self.feature_span, slice(first, first + rows - kept)
            features = slice(0, self.feature_cols)
            torch.mm(operand[first:, features], self.stacked[features, span], out=product[first:, span])
            out[kept:, : span.start].zero_()
            out[kept:, span.stop :].zero_()
            out[kept:, span].copy_(product[fresh, span])
        return out

    def product_backward(
        self, grad: Tensor, width: int, kept: int, need_x: bool
    ) -> tuple[Tensor | None, Tensor]:
        """From the gradient (n, G) of the last :meth:`product` (features of ``width`` columns, states of
        ``kept`` rows): add the stacked weights' gradient to the first of :attr:`grads` and return, in the
        products' dtype, the gradients of the features ``[x | 1]`` (n, width; None unless ``need_x``) and of
        the state columns (kept, columns of :attr:`stacked` past the features')."""
        rows = grad.shape[0]
        first, second = self.segments(rows, kept)
        grad_low = self.buffer("grad_low", first + second, grad.shape[1], low=True)
        grad_low[:kept].copy_(grad[:kept])
        grad_low[kept:first].zero_()
        grad_low[first : first + rows - kept].copy_(grad[kept:])
        grad_low[first + rows - kept :].zero_()
        operand = self.buffer("operand", first + second, self.stacked.shape[0], low=True)
        summed = self.gradients()[0]
        out = self.buffer("grad_operand", *operand.shape, low=True)
        if first:
            for cols, inputs in self.pieces:
                summed[inputs, cols].add_(torch.mm(operand[:first, inputs].t(), grad_low[:first, cols]))
            for inputs, cols in self.blocks:
                torch.mm(grad_low[:first, cols], self.stacked[inputs, cols].t(), out=out[:first, inputs])
        if second:
            span, features = self.feature_span, slice(0, self.feature_cols)
            summed[features, span].add_(torch.mm(operand[first:, features].t(), grad_low[first:, span]))
            torch.mm(grad_low[first:, span], self.stacked[features, span].t(), out=out[first:, features])
        grad_states = out[:kept, self.feature_cols :]
        if not need_x:
            return None, grad_states
        if not second:
            return out[:rows, :width], grad_states
        grad_x = self.buffer("grad_x_low", rows, width, low=True)
        grad_x[:kept].copy_(out[:kept, :width])
        grad_x[kept:].copy_(out[first : first + rows - kept, :width])
        return grad_x, grad_states

    def input_gradient(self, grad: Tensor, weight: Tensor, width: int) -> Tensor:
        """Full precision: the features' gradient (n, ``width``) = ``grad`` (n, G) @ ``weight`` (G, width
        padded by :func:`_padded_columns`), a view of a workspace matrix."""
        out = self.buffer("grad_x", grad.shape[0], weight.shape[1])
        return torch.mm(grad, weight, out=out)[:, :width]

    def widened(self, name: str, x: Tensor) -> Tensor:
        """A workspace copy of the low-precision ``x`` in the states' dtype."""
        return self.buffer(name, x.shape[0], x.shape[1]).copy_(x)

    def gradients(self) -> list[Tensor]:
        """The parameter gradients summed over the steps so far (zeros of :attr:`grad_shapes` the first
        time).

        The weights' gradients are summed transposed, (inputs, G) = ``inputs^T @ grad``: the layout in which
        these long products (n rows summed into a small matrix) run fastest on the CPU."""
        if self.grads is None:
            device, dtype = self.ws.device, self.state_dtype
            self.grads = [torch.zeros(*shape, dtype=dtype, device=device) for shape in self.grad_shapes]
        return self.grads


def _aligned(columns: int, align: int = OPERAND_ALIGN) -> int:
    """``columns`` rounded up to a multiple of ``align``."""
    return -(-columns // align) * align


def _padded_columns(weight: Tensor) -> Tensor:
    """``weight`` (G, width) with zero columns appended up to a multiple of :data:`GRAD_X_ALIGN`."""
    return F.pad(weight, (0, _aligned(weight.shape[1], GRAD_X_ALIGN) - weight.shape[1]))


def _rows_with_state(x: Tensor, states: Sequence[Tensor]) -> int:
    """m: the rows of ``x`` (the first ones) given a previous state; all of them when there is none."""
    return states[0].shape[0] if states else x.shape[0]


class _GRULayerKernel(_Kernel):
    """One ``nn.GRUCell`` on the observed rows; the gates' pre-activations are laid out (n, 4H) as
    ``[n (input side) | r | z | n (hidden side)]``: W_in x + b_in, W_ir x + b_ir + W_hr h + b_hr, ...,
    W_hn h + b_hn. The features feed the first 3H columns and the states the last 3H, each a contiguous
    block: full precision runs one GEMM of x and one of h (added into the r and z columns); low precision
    the three pieces of :meth:`_Kernel.product` (n from x, r and z from ``[x | 1 | 0 | h]``, W_hn h from h),
    with b_hn added in the states' dtype."""

    def prepare(self, cell: nn.GRUCell) -> None:
        """The GRU's weights (stacked in low precision) with the biases: ``[r, z]`` biases summed."""
        self.cell = cell
        hidden = self.hidden = cell.hidden_size
        w_ih, w_hh = cell.weight_ih.detach(), cell.weight_hh.detach()  # gates r, z, n
        b_ih, b_hh = cell.bias_ih.detach(), cell.bias_hh.detach()
        bias = torch.cat((b_ih[: 2 * hidden] + b_hh[: 2 * hidden], b_ih[2 * hidden :]))
        w_in = _input_order(_affine(w_ih, bias), hidden)  # (3H, C + 1), gates n, r, z
        self.b_hn = b_hh[2 * hidden :].to(self.state_dtype)
        if self.low:
            self.stack(w_in.t(), (0, 3 * hidden), w_hh.t(), (hidden, 4 * hidden))
            self.grad_shapes = [self.stacked.shape, self.b_hn.shape]
        else:
            self.w_in = w_in.to(self.state_dtype)
            self.w_in_grad = _padded_columns(self.w_in)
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
        _tanh(n, out=n)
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
        _sigmoid_backward(grad_h.mul_(grad), z, grad_input=d_z)
        torch.mul(grad, z, out=grad_h)  # along h' = n + z (h - n)
        _tanh_backward(grad.sub_(grad_h), n, grad_input=d_n)
        torch.mul(d_n, r, out=d_hn)
        _sigmoid_backward(hn.mul_(d_n), r, grad_input=d_r)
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


class _LSTMKernel(_Kernel):
    """One ``nn.LSTMCell`` on the observed rows: one (n, 4H) gate matrix, gates i, f, g, o in place."""

    def prepare(self, cell: nn.LSTMCell) -> None:
        """The LSTM's weights (stacked in low precision), both biases summed."""
        self.cell = cell
        self.hidden = cell.hidden_size
        w_in = _affine(cell.weight_ih.detach(), cell.bias_ih.detach() + cell.bias_hh.detach())  # (4H, C + 1)
        w_hh = cell.weight_hh.detach()
        gates = 4 * self.hidden
        if self.low:
            self.stack(w_in.t(), (0, gates), w_hh.t(), (0, gates))
            self.grad_shapes = [self.stacked.shape]
        else:
            self.w_in, self.w_hh = w_in.to(self.state_dtype), w_hh.to(self.state_dtype)
            self.w_in_grad = _padded_columns(self.w_in)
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
        _tanh(cell_input, out=cell_input)
        g[:, 3 * hidden :].sigmoid_()
        return g

    def forward(self, x: Tensor, states: States) -> States:
        """New (h, c), each (n, H) (workspace buffers), from features ``[x | 1]`` and the previous (h, c)."""
        h, c = states
        i, f, g, o = self.gates(x, h).split(self.hidden, dim=1)
        c_new = torch.mul(f, c, out=self.buffer("c", x.shape[0], self.hidden)).addcmul_(i, g)
        h_new = _tanh(c_new, out=self.buffer("h", x.shape[0], self.hidden)).mul_(o)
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
        tanh_c = _tanh(c_new, out=self.buffer("tanh_c", rows, hidden))
        _sigmoid_backward(torch.mul(grad_h, tanh_c, out=d_o), o, grad_input=d_o)
        grad_c.add_(_tanh_backward(grad_h.mul_(o), tanh_c, grad_input=grad_h))  # dL/dc'
        _sigmoid_backward(torch.mul(grad_c, g, out=d_i), i, grad_input=d_i)
        _tanh_backward(torch.mul(grad_c, i, out=d_g), g, grad_input=d_g)
        _sigmoid_backward(torch.mul(grad_c, c, out=d_f), f, grad_input=d_f)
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


class _ReplaceKernel(_Kernel):
    """``nn.Linear`` of the features; the previous state is overwritten."""

    def prepare(self, linear: nn.Linear) -> None:
        """The projection ``[weight | bias]`` (stacked in low precision)."""
        self.linear = linear
        weight = _affine(linear.weight.detach(), linear.bias.detach())  # (H, C + 1)
        if self.low:
            self.stack(weight.t(), (0, weight.shape[0]))
            self.grad_shapes = [self.stacked.shape]
        else:
            self.weight = weight.to(self.state_dtype)
            self.weight_grad = _padded_columns(self.weight)
            self.grad_shapes = [self.weight.t().shape]  # transposed: (C + 1, H)

    def forward(self, x: Tensor, states: States) -> States:
        """The new state (n, H) = linear(x) (a workspace buffer) from features ``[x | 1]``."""
        del states
        out = self.buffer("new", x.shape[0], self.linear.out_features)
        return (self.product(out, x) if self.low else torch.mm(x, self.weight.t(), out=out),)

    def backward(
        self, x: Tensor, states: States, grads: Sequence[Tensor], need_x: bool, recompute: bool = True
    ) -> tuple[Tensor | None, tuple[None]]:
        """Gradient of ``[x | 1]`` (None unless ``need_x``); the previous state gets none (overwritten). It
        recomputes nothing of size (n, H) (``recompute`` is ignored; :meth:`save` keeps nothing)."""
        del states
        (grad,) = grads
        if self.low:
            self.operand(x)  # the forward's operand, for the weights' gradient
            grad_x, _ = self.product_backward(grad, x.shape[1], x.shape[0], need_x)
            return grad_x, (None,)
        (grad_weight,) = self.gradients()
        grad_weight.addmm_(x.t(), grad)
        grad_x = self.input_gradient(grad, self.weight_grad, x.shape[1]) if need_x else None
        return grad_x, (None,)

    def parameter_grads(self) -> tuple[Tensor, ...]:
        """Gradients of (weight, bias); zeros when no step ran."""
        inputs = self.linear.in_features
        weight = self.gradients()[0][: inputs + 1].t()  # either layout is transposed, (C + 1 [+ pad], H)
        return weight[:, :inputs].contiguous(), weight[:, inputs].clone()


Kernel = _GRUStackKernel | _LSTMKernel | _ReplaceKernel
"""A rule bound to dtypes and a workspace: ``forward(x, states)``, ``backward(x, states, grads, need_x,
recompute)``, ``parameter_grads()`` (aligned with the rule's ``parameters``), and ``saved_columns()``,
``save()``, ``restore_saved(buffers)`` (a forward step's buffers kept for its backward)."""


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
        self.skips_zero_states = False  # the kernel takes a previous (h, c) for every row

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """(weight_ih, weight_hh, bias_ih, bias_hh)."""
        return tuple(self.cell.parameters())

    def bind(self, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace) -> _LSTMKernel:
        """The kernel of this cell with products in ``product_dtype`` and states in ``state_dtype``."""
        return _LSTMKernel(self.cell, product_dtype, state_dtype, ws, 0)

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
        self.skips_zero_states = True  # the previous state is not read at all

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """(weight, bias)."""
        return tuple(self.linear.parameters())

    def bind(self, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace) -> _ReplaceKernel:
        """The kernel of this projection with products in ``product_dtype``."""
        return _ReplaceKernel(self.linear, product_dtype, state_dtype, ws, 0)

    def output(self, states: States) -> Tensor:
        """The memory: the state."""
        return states[0]


Rule = GRUStack | LSTMRule | ReplaceRule
"""Any update rule: ``parameters``, ``num_states``, ``hidden_size``, ``skips_zero_states`` (its kernels take
previous states for the first m of n rows only, the others' being zero), ``bind``, ``output``."""
