"""The replace family's update rule and hand-written kernel: the observed rows become ``linear(x)``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from t4m.models.memory.kernel import KernelBase, affine, padded_columns
from t4m.models.memory.rules import States
from t4m.models.memory.workspace import Workspace


class _ReplaceKernel(KernelBase):
    """``nn.Linear`` of the features; the previous state is overwritten."""

    def prepare(self, linear: nn.Linear) -> None:
        """The projection ``[weight | bias]`` (stacked in low precision)."""
        self.linear = linear
        weight = affine(linear.weight.detach(), linear.bias.detach())  # (H, C + 1)
        if self.low:
            self.stack(weight.t(), (0, weight.shape[0]))
            self.grad_shapes = [self.stacked.shape]
        else:
            self.weight = weight.to(self.state_dtype)
            self.weight_grad = padded_columns(self.weight)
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

    def step(self, x: Tensor, states: Sequence[Tensor]) -> States:
        """The projection of features x (n, C); the previous state is not read."""
        del states
        return (self.linear(x),)

    def output(self, states: States) -> Tensor:
        """The memory: the state."""
        return states[0]
