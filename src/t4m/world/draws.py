"""Scalar random draws from a ``torch.Generator``, shared by the world's scene, furniture and material
generators (one draw of ``torch.rand`` each, so a seed gives the same world)."""

from __future__ import annotations

import torch

__all__ = ["chance", "uniform"]


def uniform(generator: torch.Generator, low: float, high: float) -> float:
    """A float uniform in ``[low, high)``."""
    return low + (high - low) * float(torch.rand((), generator=generator))


def chance(generator: torch.Generator, p: float) -> bool:
    """True with probability ``p``."""
    return float(torch.rand((), generator=generator)) < p
