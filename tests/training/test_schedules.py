"""The learning-rate schedules."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.training.schedules import step_decay, warmup_cosine


def _lrs(scheduler, steps: int) -> list[float]:
    lrs = []
    for _ in range(steps):
        lrs.append(scheduler.get_last_lr()[0])
        scheduler.optimizer.step()
        scheduler.step()
    return lrs


def test_step_decay_is_the_published_lambda() -> None:
    optimizer = torch.optim.AdamW([torch.zeros(1, requires_grad=True)], lr=6e-5)
    lrs = _lrs(step_decay(optimizer, gamma=0.8, step_epochs=30), 91)
    assert lrs[29] == pytest.approx(6e-5) and lrs[30] == pytest.approx(6e-5 * 0.8)
    assert lrs[90] == pytest.approx(6e-5 * 0.8**3)


def test_warmup_cosine_rises_then_anneals_to_zero() -> None:
    optimizer = torch.optim.AdamW([torch.zeros(1, requires_grad=True)], lr=1e-3)
    lrs = _lrs(warmup_cosine(optimizer, total_steps=100, warmup_steps=10), 101)
    assert lrs[0] == pytest.approx(1e-3 / 11)
    assert max(lrs) == pytest.approx(1e-3) and lrs.index(max(lrs)) == 10
    assert lrs[55] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi * 45 / 90)))
    assert lrs[100] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("kwargs", [{"total_steps": 0}, {"total_steps": 10, "warmup_steps": -1}])
def test_warmup_cosine_rejects_bad_lengths(kwargs) -> None:
    optimizer = torch.optim.AdamW([torch.zeros(1, requires_grad=True)], lr=1e-3)
    with pytest.raises(ValueError, match="total_steps"):
        warmup_cosine(optimizer, **kwargs)
