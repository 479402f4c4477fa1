"""A batch in which no cell is observed gives every memory parameter a zero gradient, not None.

DDP (with ``find_unused_parameters=False``) expects a gradient for every parameter in every step; a
parameter left at None stops the next step ("Expected to have finished reduction in the prior iteration").
"""

from __future__ import annotations

import pytest
import torch

from t4m.models.memory import build_memory, list_memories


@pytest.mark.parametrize("checkpoint", [False, True])
@pytest.mark.parametrize("name", list_memories())
def test_unobserved_batch_gives_zero_recurrent_grads(name: str, checkpoint: bool) -> None:
    memory = build_memory(name, in_channels=5, hidden_size=8, checkpoint=checkpoint)
    features = torch.randn(2, 3, 5, 4, 4, requires_grad=True)
    indices = torch.full((2, 3, 6 * 7), -1, dtype=torch.long)  # no frame sees any cell
    memory(features, indices, (16, 16), (6, 7)).square().sum().backward()
    recurrent = {id(p) for d in memory.directions() for p in d.rule.parameters}
    assert recurrent  # the memory has recurrent parameters to check
    for pname, p in memory.named_parameters():
        assert p.grad is not None, pname
        if id(p) in recurrent:
            assert torch.equal(p.grad, torch.zeros_like(p)), pname
    assert torch.equal(features.grad, torch.zeros_like(features))


def test_observed_batch_still_gives_nonzero_recurrent_grads() -> None:
    memory = build_memory("gru", in_channels=5, hidden_size=8)
    features = torch.randn(1, 2, 5, 4, 4)
    indices = torch.full((1, 2, 6 * 7), -1, dtype=torch.long)
    indices[0, :, :5] = torch.arange(5)  # both frames see five cells: the second step reads their states
    memory(features, indices, (16, 16), (6, 7)).square().sum().backward()
    assert all(p.grad.abs().sum() > 0 for d in memory.directions() for p in d.rule.parameters)
