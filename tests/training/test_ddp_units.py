"""The DDP pieces in one process: evaluation shards, the empty-batch stand-in, its zero loss, the resumed
random states of old and resized checkpoints, the resident memory without the other processes."""

from __future__ import annotations

import logging
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
import torch
from torch import nn
from torch.utils.data import TensorDataset

import t4m.data.loading as loading
from t4m.data.loading import CropLoader, EmptyBatch, EpochSampler, ShardSampler, UnreadableCrop
from t4m.training.preemption import ResumeState, collect_rng_states
from t4m.training.resources import process_rss
from t4m.training.tasks.losses import zero_loss


def _as_process(monkeypatch: pytest.MonkeyPatch, world: int, rank: int) -> None:
    monkeypatch.setattr(loading, "world_and_rank", lambda: (world, rank))


def test_shards_hold_every_crop_once(monkeypatch: pytest.MonkeyPatch) -> None:
    data = TensorDataset(torch.arange(5))
    assert list(ShardSampler(data)) == [0, 1, 2, 3, 4]  # one process: every crop in order
    shards = []
    for rank in (0, 1):
        _as_process(monkeypatch, 2, rank)
        sampler = ShardSampler(data)
        shards.append(list(sampler))
        assert len(sampler) == len(shards[-1])
    assert shards == [[0, 2, 4], [1, 3]]  # no crop repeated to even the shards out
    _as_process(monkeypatch, 8, 0)
    with pytest.raises(ValueError, match="5 crops to evaluate on 8 processes"):
        list(ShardSampler(data))


class _Unreadable(torch.utils.data.Dataset):
    """Two crops, the second unreadable."""

    def __len__(self) -> int:
        return 2

    def __getitem__(self, i: int):
        return {"depth": torch.zeros(1, 2, 2)} if i == 0 else UnreadableCrop("b", "Cannot read b.h5")


@pytest.mark.parametrize("world", [1, 2])
def test_a_batch_of_unreadable_crops_is_left_out_alone_and_a_stand_in_under_ddp(
    monkeypatch: pytest.MonkeyPatch, world: int
) -> None:
    _as_process(monkeypatch, world, 0)
    loader = CropLoader(_Unreadable(), batch_size=1, sampler=EpochSampler(_Unreadable(), shuffle=False))
    training = CropLoader(
        _Unreadable(), batch_size=1, sampler=EpochSampler(_Unreadable(), shuffle=False), keep_empty=True
    )
    evaluation, batches = list(loader), list(training)
    assert isinstance(evaluation[0], dict) and isinstance(batches[0], dict)
    if world == 1:
        assert len(evaluation) == 1  # evaluation leaves it out
        assert batches[1] is None  # Lightning skips the step
    else:  # every process steps
        assert isinstance(evaluation[1], EmptyBatch) and evaluation[1].crops == 1
        assert isinstance(batches[1], EmptyBatch) and batches[1].crops == 1
    assert [c.name for c in training.skipped] == ["b"]


def test_zero_loss_gives_every_trainable_parameter_a_zero_gradient() -> None:
    model = nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 2))
    model[0].bias.requires_grad_(False)
    loss = zero_loss(model)
    loss.backward()
    assert float(loss.detach()) == 0.0
    assert model[0].bias.grad is None
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert all(torch.equal(p.grad, torch.zeros_like(p)) for p in trainable)


def _resume(state: dict, world: int, rank: int) -> None:
    callback = ResumeState()
    callback.load_state_dict(state)
    callback.on_train_start(SimpleNamespace(world_size=world, global_rank=rank, train_dataloader=None), None)


def test_each_process_restores_its_own_random_states() -> None:
    torch.manual_seed(1)
    first = collect_rng_states()
    torch.manual_seed(2)
    second = collect_rng_states()
    _resume({"rng": first, "rng_ranks": [first, second]}, world=2, rank=1)
    assert torch.equal(torch.get_rng_state(), second["torch"])


def test_old_and_resized_checkpoints_restore_process_0s_states(caplog: pytest.LogCaptureFixture) -> None:
    torch.manual_seed(1)
    first = collect_rng_states()
    torch.manual_seed(2)
    _resume({"rng": first}, world=2, rank=1)  # written before per-process states were kept
    assert torch.equal(torch.get_rng_state(), first["torch"])
    torch.manual_seed(2)
    with caplog.at_level(logging.WARNING):
        _resume({"rng": first, "rng_ranks": [first]}, world=2, rank=1)
    assert torch.equal(torch.get_rng_state(), first["torch"])
    assert "random states of 1 processes, resumed on 2" in caplog.text


def test_resident_memory_leaves_out_the_named_processes() -> None:
    code = "import time; x = b'x' * (200 * 2**20); time.sleep(60)"  # a child holding 200 MiB
    child = subprocess.Popen([sys.executable, "-c", code])
    try:
        time.sleep(2.0)
        with_child, without = process_rss(), process_rss(frozenset({child.pid}))
        assert with_child - without > 150 * 2**20
    finally:
        child.kill()
        child.wait()
