"""The ``cell`` memory: any recurrent cell class, run on the observed cells with autograd.

``build_memory("cell", cell_class="torch.nn.RNNCell")`` (``model/memory=cell
model.memory.cell_class=torch.nn.RNNCell``) builds ``cell_class(in_channels, hidden_size)`` as ``rnn`` and
calls it as ``rnn(x, h) -> h`` on the map cells observed at each step, through the same scan as the other
memories (:func:`t4m.models.memory.scan.scan`, :mod:`t4m.models.memory.autograd`): autograd differentiates
the cell, so a new cell needs no hand-written backward. With ``bidirectional`` a second cell (``rnn_r``)
runs over t = T-1..0 and BAM's fusion (``fuse``, a 1x1 conv 2H -> H) merges the two memories. The GRU,
LSTM and replace rules keep their hand-written kernels (the ``gru``, ``bam``, ``lstm``, ``replace``, ...
memories); ``cell_class=torch.nn.GRUCell`` computes what ``gru`` (and, bidirectional, ``bam``) does.

Under mixed precision the cell runs under ``torch.autocast`` (its matrix products in bf16 / fp16) while the
map states stay float32: a cell whose ops need operands of one dtype (``torch.lerp``) converts them.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.base import SAVED_GATES_MIB, AllocentricMemory
from t4m.models.memory.registry import register_memory
from t4m.models.memory.rules import Direction, States

DEFAULT_CELL_CLASS = "torch.nn.GRUCell"
"""The ``cell`` memory's cell when none is named."""

_PATH_HINT = "e.g. torch.nn.RNNCell, or mypackage.cells.MyCell from an installed module or one on PYTHONPATH"

_STATES_HINT = "a cell with several states, such as torch.nn.LSTMCell, is the lstm memory"


def resolve_cell_class(cell_class: str | type) -> type[nn.Module]:
    """The class an import path ``"package.module.Class"`` names (a class is returned as it is).

    Raises:
        ValueError: if no module of the path can be imported, the module has no such attribute, or it is
            not a ``torch.nn.Module`` subclass (the message says which).
    """
    if isinstance(cell_class, str):
        path = cell_class.strip()
        parts = path.split(".")
        if len(parts) < 2 or not all(part.isidentifier() for part in parts):
            raise ValueError(
                f"cell_class must be a class's import path 'module.Class' ({_PATH_HINT}), got {path!r}"
            )
        found = _import_attribute(path, parts)
    else:
        path, found = getattr(cell_class, "__qualname__", repr(cell_class)), cell_class
    if not (isinstance(found, type) and issubclass(found, nn.Module)):
        raise ValueError(
            f"cell_class {path!r} must be a torch.nn.Module subclass (its parameters train with the model), "
            f"got {found!r}"
        )
    return found


def _import_attribute(path: str, parts: Sequence[str]) -> object:
    """The object ``path`` names: the longest importable module prefix of ``parts``, then attributes."""
    for split in range(len(parts) - 1, 0, -1):
        module_name = ".".join(parts[:split])
        try:
            found: object = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name is not None and f"{module_name}.".startswith(f"{error.name}."):
                continue  # this prefix is not a module: try a shorter one
            raise ValueError(f"cell_class {path!r}: importing {module_name!r} failed: {error}") from error
        for depth, attribute in enumerate(parts[split:], start=split):
            if not hasattr(found, attribute):
                owner = ".".join(parts[:depth])
                raise ValueError(
                    f"cell_class {path!r}: {owner!r} has no attribute {attribute!r} ({_PATH_HINT})"
                )
            found = getattr(found, attribute)
        return found
    raise ValueError(f"cell_class {path!r}: no module {parts[0]!r} can be imported ({_PATH_HINT})")


def build_cell(cell_class: type[nn.Module], input_size: int, hidden_size: int) -> nn.Module:
    """``cell_class(input_size, hidden_size)``, checked to be called as ``cell(x, h) -> h``: one call on
    two zero rows, x (2, input_size) and h (2, hidden_size), in eval mode without gradients.

    Raises:
        ValueError: if the constructor or the call fails, or the call returns anything but the new state
            h, a (2, hidden_size) tensor.
    """
    name = f"{cell_class.__module__}.{cell_class.__qualname__}"
    try:
        cell = cell_class(input_size, hidden_size)
    except TypeError as error:
        raise ValueError(
            f"cell_class {name} must be built as cell_class(input_size, hidden_size); "
            f"{cell_class.__qualname__}({input_size}, {hidden_size}) raised TypeError: {error}. Wrap it in a "
            "class with that constructor"
        ) from error
    like = next(cell.parameters(), None)
    like = torch.empty(0) if like is None else like
    training = cell.training
    cell.eval()
    try:
        with torch.no_grad():
            new = cell(like.new_zeros(2, input_size), like.new_zeros(2, hidden_size))
    except (TypeError, ValueError, RuntimeError) as error:
        raise ValueError(
            f"cell_class {name} must be called as cell(x, h) -> h with x (n, {input_size}) and h "
            f"(n, {hidden_size}); the call raised {type(error).__name__}: {error} ({_STATES_HINT})"
        ) from error
    finally:
        cell.train(training)
    if not isinstance(new, Tensor) or tuple(new.shape) != (2, hidden_size):
        got = f"shape {tuple(new.shape)}" if isinstance(new, Tensor) else f"a {type(new).__name__}"
        raise ValueError(
            f"cell_class {name}: cell(x, h) must return the new state h, a tensor (n, {hidden_size}), got "
            f"{got} for n = 2 ({_STATES_HINT})"
        )
    return cell


class CellRule:
    """A cell called as ``cell(x, h) -> h`` per step; the memory is h. No kernel: the scan runs it with
    autograd (:func:`~t4m.models.memory.autograd.autograd_steps`).

    Args:
        cell: the cell module (input size C, hidden size H).
        hidden_size: H.
    """

    def __init__(self, cell: nn.Module, hidden_size: int) -> None:
        self.cell = cell
        self.hidden_size = hidden_size
        self.num_states = 1
        self.skips_zero_states = False

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """The cell's parameters."""
        return tuple(self.cell.parameters())

    def step(self, x: Tensor, states: Sequence[Tensor]) -> States:
        """``(cell(x, h),)`` for features x (n, C) and states h (n, H)."""
        return (self.cell(x, states[0]),)

    def output(self, states: States) -> Tensor:
        """The memory: h."""
        return states[0]


@register_memory("cell")
class CellMemory(AllocentricMemory):
    """Any cell ``cell_class(C, H)`` called as ``cell(x, h) -> h``: forward (``rnn``) or bidirectional.

    Forward: h_0 = 0, at step t every cell observed at t gets ``h = rnn(x_t, h)``; the memory is the final h
    (B, H, Hm, Wm), ``out_channels`` = H. Bidirectional: ``rnn_r`` does the same over t = T-1..0 from its own
    zero state; the two final memories are concatenated (forward first) and fused by a 1x1 conv 2H -> H with
    bias (``fuse``), as in BAM. The cells keep their class's initialisation.

    Args:
        cell_class: import path of the cell class (``"torch.nn.RNNCell"``, ``"mypackage.cells.MyCell"``) or
            the class.
        bidirectional: add the backward cell and the fusion.
        in_channels, hidden_size, checkpoint, segment_steps, saved_gates_mib: as in
            :class:`~t4m.models.memory.base.AllocentricMemory` (no gates are saved: autograd keeps what the
            cell's operations need).
    """

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        cell_class: str | type = DEFAULT_CELL_CLASS,
        bidirectional: bool = False,
        checkpoint: bool = False,
        segment_steps: int | None = None,
        saved_gates_mib: float | str = SAVED_GATES_MIB,
    ) -> None:
        self.cell_class = resolve_cell_class(cell_class)  # read by build() while the base constructor builds
        self.bidirectional = bidirectional
        super().__init__(in_channels, hidden_size, checkpoint, segment_steps, saved_gates_mib)

    def build(self) -> None:
        """``rnn`` (C -> H); with :attr:`bidirectional` also ``rnn_r`` and ``fuse`` (2H -> H)."""
        hidden = self.out_channels = self.hidden_size
        self.rnn = build_cell(self.cell_class, self.in_channels, hidden)
        self.rnn_r = build_cell(self.cell_class, self.in_channels, hidden) if self.bidirectional else None
        self.fuse = nn.Conv2d(2 * hidden, hidden, kernel_size=1, bias=True) if self.bidirectional else None

    def directions(self) -> list[Direction]:
        """Forward, then backward when bidirectional."""
        forward = [Direction(CellRule(self.rnn, self.hidden_size), reverse=False)]
        if self.rnn_r is None:
            return forward
        return [*forward, Direction(CellRule(self.rnn_r, self.hidden_size), reverse=True)]

    def head(self, memory: Tensor) -> Tensor:
        """``fuse`` (B, 2H, Hm, Wm) -> (B, H, Hm, Wm) when bidirectional, else identity."""
        return memory if self.fuse is None else self.fuse(memory)

    def extra_repr(self) -> str:
        name = f"{self.cell_class.__module__}.{self.cell_class.__qualname__}"
        return f"{super().extra_repr()}, cell_class={name}, bidirectional={self.bidirectional}"
