"""What every hand-written kernel shares: the operand layout, the low-precision GEMMs, the summed gradients.

``rule.bind(product_dtype, state_dtype, workspace)`` (:class:`~t4m.models.memory.rules.KernelRule`) gives a
kernel with ``forward`` (new states of the rows) and ``backward`` (gradients of the rows' features and
previous states, the parameters' gradients summed over the steps in ``parameter_grads``), written out by
hand: a step recomputes its gates from the previous rows and the features and runs each product once, with
no autograd graph (whose slicing backward zero-fills full-size tensors at every step). A scan may instead
keep the gates of a step's forward for its backward (``kernel.save()``, within a memory budget):
``backward(..., recompute=False)`` then skips recomputing, with the same values to the bit.

Rows whose previous state is zero (cells observed for the first time, from a zero initial state) skip the
hidden-side products: a kernel of a rule with ``skips_zero_states`` takes the n rows' features and only the
first m <= n rows' previous states, the last n - m rows' states being zero. Their hidden-side products are
``0 @ W_hh^T = 0`` (and add nothing to the weights' gradients), so only the biases remain.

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

from t4m.models.memory.workspace import Workspace, padded_rows

sigmoid_backward = torch.ops.aten.sigmoid_backward.grad_input  # grad * y * (1 - y), written into grad_input
tanh_backward = torch.ops.aten.tanh_backward.grad_input  # grad * (1 - y^2), written into grad_input


def fast_tanh(x: Tensor, out: Tensor) -> Tensor:
    """``out`` = tanh(x) (``out`` may be ``x``). On the CPU as 2 sigmoid(2x) - 1: PyTorch's vectorised CPU
    sigmoid is several times faster than its tanh, at an absolute error of at most 2e-7 in float32 (tanh's:
    3e-8); elsewhere ``torch.tanh``."""
    if x.device.type != "cpu":
        return torch.tanh(x, out=out)
    return torch.mul(x, 2.0, out=out).sigmoid_().mul_(2.0).sub_(1.0)


OPERAND_ALIGN = 32
"""Columns of the low-precision operand ``[x | 1 | h | 0]`` are padded to a multiple of this (bf16 GEMM
tiles on AMX / tensor cores work on blocks of 16 or 32)."""

GRAD_X_ALIGN = 8
"""The full-precision product of the features' gradient runs on output columns padded to a multiple of this
(``[x | 1]``'s C + 1 columns, zero weights beyond them): on the CPU a float32 GEMM with a ragged output width
such as 65 runs markedly slower than one padded to 72, more than the padded columns' extra work."""


def with_ones(x: Tensor) -> Tensor:
    """``[x | 1]`` (n, C + 1): the features as the kernels take them (the ones column adds the biases in the
    input-side GEMM, and their gradients come out of the weight-gradient GEMM)."""
    return torch.cat((x, x.new_ones(x.shape[0], 1)), dim=1)


def affine(weight: Tensor, bias: Tensor) -> Tensor:
    """(G, C + 1) ``[weight | bias]``, the weights of ``[x | 1]``."""
    return torch.cat((weight, bias[:, None]), dim=1)


class KernelBase:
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
        align = aligned(features.shape[0])
        rows = align if states is None else align + aligned(states.shape[0])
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
        rows, width, kept = x.shape[0], x.shape[1], rows_with_state(x, states)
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
        rows, kept = x.shape[0], rows_with_state(x, states)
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
        padded by :func:`padded_columns`), a view of a workspace matrix."""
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


def aligned(columns: int, align: int = OPERAND_ALIGN) -> int:
    """``columns`` rounded up to a multiple of ``align``."""
    return -(-columns // align) * align


def padded_columns(weight: Tensor) -> Tensor:
    """``weight`` (G, width) with zero columns appended up to a multiple of :data:`GRAD_X_ALIGN`."""
    return F.pad(weight, (0, aligned(weight.shape[1], GRAD_X_ALIGN) - weight.shape[1]))


def rows_with_state(x: Tensor, states: Sequence[Tensor]) -> int:
    """m: the rows of ``x`` (the first ones) given a previous state; all of them when there is none."""
    return states[0].shape[0] if states else x.shape[0]
