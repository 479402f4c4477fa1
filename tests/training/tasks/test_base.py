"""The task base: its class weights from the training split's labels, its checks."""

from __future__ import annotations

import pytest
import torch

from t4m.training.tasks.base import MapTask
from t4m.training.tasks.losses import balanced_class_weights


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
