"""What a memory's recurrence steps: an update rule, and the hand-written kernel some rules bind to.

A rule updates the n map rows observed at one step from their features x (n, C) and previous states
((n, H) tensors, ``num_states`` of them). Every rule has :meth:`Rule.step`, the update as calls of its
modules, differentiated by autograd (:mod:`t4m.models.memory.autograd`). The GRU, LSTM and replace rules
are also :class:`KernelRule`: :meth:`KernelRule.bind` gives the hand-written kernel of the fast path
(:mod:`t4m.models.memory.gru_kernel`, :mod:`~t4m.models.memory.lstm_kernel`,
:mod:`~t4m.models.memory.replace_kernel`), which the scan uses instead; a rule without one (the ``cell``
memory's :class:`~t4m.models.memory.cell.CellRule`) runs on the autograd path only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import torch
from torch import Tensor, nn

from t4m.models.memory.workspace import Workspace

States = tuple[Tensor, ...]
"""The per-entry states of one direction: (n, hidden_size) tensors (one per GRU layer; h and c for LSTM)."""

GRU_INIT_RANGE: float = 0.01
"""Half-width of the uniform initialisation of the recurrent cells' weights and input bias (SMNet)."""


def published_init(cell: nn.RNNCellBase) -> nn.RNNCellBase:
    """Weights and ``bias_ih`` ~ U(-0.01, 0.01), ``bias_hh`` = 0, as in the published SMNet/Trans4Map code."""
    with torch.no_grad():
        for param in (cell.weight_ih, cell.weight_hh, cell.bias_ih):
            param.uniform_(-GRU_INIT_RANGE, GRU_INIT_RANGE)
        cell.bias_hh.zero_()
    return cell


class Rule(Protocol):
    """An update rule (its parameters belong to the memory module).

    Attributes:
        hidden_size: H, the channels of each state.
        num_states: how many (n, H) states a row carries.
        skips_zero_states: whether its kernel takes previous states for the first m of n rows only, the
            others' being zero (:func:`t4m.models.memory.scan.step_rows` then orders the rows).
    """

    hidden_size: int
    num_states: int
    skips_zero_states: bool

    @property
    def parameters(self) -> tuple[Tensor, ...]:
        """The parameters the rule's step reads (every one gets a gradient in every backward)."""
        ...

    def step(self, x: Tensor, states: Sequence[Tensor]) -> States:
        """New states (``num_states`` tensors (n, H)) of rows with features x (n, C) and previous states,
        computed by the rule's modules (autograd records it)."""
        ...

    def output(self, states: States) -> Tensor:
        """The memory of a direction, (rows, H), from its final states."""
        ...


class Kernel(Protocol):
    """A rule bound to dtypes and a workspace: the hand-written forward and backward of one step."""

    def forward(self, x: Tensor, states: States) -> States:
        """New states of rows with features ``[x | 1]`` (workspace buffers)."""
        ...

    def backward(
        self, x: Tensor, states: States, grads: Sequence[Tensor], need_x: bool, recompute: bool = True
    ) -> tuple[Tensor | None, tuple[Tensor | None, ...]]:
        """Gradients of ``[x | 1]`` (None unless ``need_x``) and of the previous states (None: overwritten)
        from those of the new states (consumed); the parameters' gradients are summed over the steps."""
        ...

    def parameter_grads(self) -> tuple[Tensor, ...]:
        """The parameters' gradients summed over the steps, aligned with the rule's ``parameters``."""
        ...

    def saved_columns(self) -> int:
        """Columns (states' dtype) per workspace row of the buffers :meth:`save` keeps."""
        ...

    def save(self) -> tuple[Tensor, ...]:
        """The last forward step's buffers that its backward would otherwise recompute."""
        ...

    def restore_saved(self, buffers: Sequence[Tensor]) -> None:
        """Put a step's :meth:`save` back into the workspace for ``backward(..., recompute=False)``."""
        ...


@runtime_checkable
class KernelRule(Rule, Protocol):
    """A rule with a hand-written kernel: the scan's fast path."""

    def bind(self, product_dtype: torch.dtype, state_dtype: torch.dtype, ws: Workspace) -> Kernel:
        """The kernel with products in ``product_dtype`` and states in ``state_dtype``."""
        ...


class Direction(NamedTuple):
    """One recurrence of a memory.

    Attributes:
        rule: the update rule (its parameters belong to the memory module).
        reverse: False for t = 0..T-1, True for t = T-1..0.
    """

    rule: Rule
    reverse: bool
