"""Gradients with their parameters' strides, so that DDP's gradient buckets take them without copies.

oneDNN (and cuDNN) return the weight gradient of a 1x1 or depthwise convolution (weights (O, I, 1, 1) or
(O, 1, k, k)) with channels-last strides: the same bytes in the same order as the parameter, but other
strides on the size-1 dimensions. Autograd's layout contract ignores size-1 dimensions and keeps such a
gradient as it is; DDP's reducer compares all strides, warns "Grad strides do not match bucket view strides"
on every step and copies the gradient into its bucket. :func:`match_gradient_strides` gives those gradients
their parameters' strides, a view of the same memory (no copy); gradients whose layout really differs are
left alone (autograd then copies them to the parameter's layout itself).
"""

from __future__ import annotations

from torch import Tensor, nn


def same_layout(tensor: Tensor, stride: tuple[int, ...]) -> bool:
    """Whether ``tensor`` with ``stride`` instead of its own would address the same elements: equal strides
    on every dimension of size > 1."""
    return all(size == 1 or a == b for size, a, b in zip(tensor.shape, tensor.stride(), stride, strict=True))


class RestrideGradient:
    """Gradient hook of one parameter: its gradient, viewed with the parameter's strides where they only
    differ on size-1 dimensions (a picklable callable, so that hooked modules still pickle)."""

    def __init__(self, param: Tensor) -> None:
        self.stride = tuple(param.stride())

    def __call__(self, grad: Tensor) -> Tensor:
        if grad.stride() == self.stride or not same_layout(grad, self.stride):
            return grad
        return grad.as_strided(grad.shape, self.stride, grad.storage_offset())


def match_gradient_strides(module: nn.Module) -> nn.Module:
    """Register :class:`RestrideGradient` on every parameter of ``module`` that has size-1 dimensions.

    Returns:
        ``module`` itself.
    """
    for param in module.parameters():
        if param.requires_grad and param.ndim > 1 and 1 in param.shape:
            param.register_hook(RestrideGradient(param))
    return module
