"""Learning-rate schedules of the published recipe."""

from __future__ import annotations

from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


def step_decay(optimizer: Optimizer, gamma: float = 0.8, step_epochs: int = 30) -> LambdaLR:
    """LambdaLR with factor ``gamma ** (epoch // step_epochs)`` (Trans4Map: 0.8 every 30 epochs)."""
    if step_epochs < 1:
        raise ValueError(f"step_epochs must be >= 1, got {step_epochs}.")
    return LambdaLR(optimizer, lambda epoch: gamma ** (epoch // step_epochs))
