"""The map loss on observed cells, its class weights."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from t4m.training.tasks.losses import balanced_class_weights, observed_cross_entropy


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
