"""Loss, schedules and the baseline reference of the training package."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from t4m.training.module import MapTask, balanced_class_weights, observed_cross_entropy
from t4m.training.schedules import step_decay, warmup_cosine


def test_loss_averages_over_observed_cells_only() -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 13, 4, 5, generator=g)
    target = torch.randint(0, 13, (2, 4, 5), generator=g)
    mask = torch.rand(2, 4, 5, generator=g) > 0.5
    expected = F.cross_entropy(logits.permute(0, 2, 3, 1)[mask], target[mask])
    assert observed_cross_entropy(logits, target, mask) == pytest.approx(float(expected), rel=1e-6)


def test_loss_without_observed_cells_is_zero_and_differentiable() -> None:
    logits = torch.randn(1, 13, 3, 3, requires_grad=True)
    loss = observed_cross_entropy(
        logits, torch.zeros(1, 3, 3, dtype=torch.long), torch.zeros(1, 3, 3, dtype=bool)
    )
    loss.backward()
    assert float(loss) == 0.0 and logits.grad is not None


def test_weighted_loss_is_the_weighted_cross_entropy_of_the_observed_cells() -> None:
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(2, 13, 4, 5, generator=g)
    target = torch.randint(0, 13, (2, 4, 5), generator=g)
    mask = torch.rand(2, 4, 5, generator=g) > 0.4
    weights = torch.rand(13, generator=g) + 0.1
    expected = F.cross_entropy(logits.permute(0, 2, 3, 1)[mask], target[mask], weight=weights)
    loss = observed_cross_entropy(logits, target, mask, weights)
    assert loss == pytest.approx(float(expected), rel=1e-6)


def test_balanced_class_weights_equalise_the_classes_at_power_one() -> None:
    counts = torch.tensor([600, 300, 100, 0])
    assert torch.equal(balanced_class_weights(counts, 0.0), torch.ones(4))
    inverse = balanced_class_weights(counts, 1.0)
    assert torch.allclose(inverse[:3] * counts[:3], torch.full((3,), 1000 / 3))  # each class weighs the same
    assert inverse[3] == 1.0  # a label that never occurs has no cell to weigh
    root = balanced_class_weights(counts, 0.5)
    assert float((root[:3] * counts[:3]).sum()) == pytest.approx(1000.0)  # the cells' mean weight is 1
    assert root[2] / root[0] == pytest.approx(6**0.5)


def test_balanced_class_weights_stay_finite_above_power_one_with_an_absent_label() -> None:
    counts = torch.tensor([600, 300, 100, 0])
    square = balanced_class_weights(counts, 2.0)
    assert torch.isfinite(square).all()
    assert square[3] == 1.0
    assert float((square[:3] * counts[:3]).sum()) == pytest.approx(1000.0)
    assert square[2] / square[0] == pytest.approx(36.0)


class _GroundTruth:
    """A stand-in data module whose training split holds the given (semmap, observed) maps."""

    def __init__(self, maps: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        self.maps = maps

    def dataset(self, split: str) -> _GroundTruth:
        return self

    def ground_truth(self):
        return iter(self.maps)


def test_task_counts_its_class_weights_on_the_observed_training_cells() -> None:
    semmap = torch.tensor([[0, 0, 0, 1], [1, 2, 2, 2]])
    observed = torch.tensor([[True, True, True, True], [True, False, False, True]])  # 3 x 0, 2 x 1, 1 x 2
    task = MapTask(torch.nn.Identity(), None, class_balance=1.0)
    assert task.loss_weights() is not None
    task.count_class_weights(_GroundTruth([(semmap, observed)]))
    expected = balanced_class_weights(torch.tensor([3, 2, 1] + [0] * 10), 1.0)
    assert torch.allclose(task.class_weights, expected) and task.class_weights[0] == pytest.approx(2 / 3)
    assert MapTask(torch.nn.Identity(), None).loss_weights() is None  # published: the plain cross-entropy


def test_task_refuses_a_negative_class_balance_and_a_foreign_data_module() -> None:
    with pytest.raises(ValueError, match="class_balance must be >= 0"):
        MapTask(torch.nn.Identity(), None, class_balance=-0.5)
    task = MapTask(torch.nn.Identity(), None, class_balance=0.5)
    with pytest.raises(ValueError, match="needs a t4m data module"):
        task.count_class_weights(object())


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
