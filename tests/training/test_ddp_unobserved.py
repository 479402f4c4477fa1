"""DDP steps go on, in step, when one process's crop has no observed cell.

Two CPU processes (gloo) train a memory + head under ``DistributedDataParallel`` with
``find_unused_parameters=False``; process 1 never observes a cell, so its memory's scan runs no step and
returns zero gradients for the recurrent parameters (tests/models/test_memory_unobserved.py).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from t4m.models.memory import build_memory

MAP = (6, 7)
IMAGE = (16, 16)


class _Mapper(nn.Module):
    """A memory and a 1x1 convolution head: (B, T, C, h, w) features + indices -> (B, 3, Hm, Wm)."""

    def __init__(self) -> None:
        super().__init__()
        self.memory = build_memory("bigru_concat", in_channels=5, hidden_size=8)
        self.head = nn.Conv2d(self.memory.out_channels, 3, 1)

    def forward(self, features: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        return self.head(self.memory(features, indices, IMAGE, MAP))


def _worker(rank: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.manual_seed(0)
    model = DistributedDataParallel(_Mapper(), find_unused_parameters=False)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    g = torch.Generator().manual_seed(rank)
    for _ in range(2):
        features = torch.randn(1, 2, 5, 4, 4, generator=g)
        indices = torch.full((1, 2, MAP[0] * MAP[1]), -1, dtype=torch.long)
        if rank == 0:
            indices[0, :, :10] = torch.randint(0, IMAGE[0] * IMAGE[1], (2, 10), generator=g)
        optimizer.zero_grad()
        model(features, indices).square().mean().backward()
        optimizer.step()
    torch.save([p.detach() for p in model.parameters()], Path(out) / f"rank{rank}.pt")
    dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_steps_with_a_process_that_observes_nothing(tmp_path: Path) -> None:
    mp.spawn(_worker, args=(_free_port(), str(tmp_path)), nprocs=2, join=True)
    weights = [torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1)]
    for a, b in zip(*weights, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)  # the processes stay in step
    torch.manual_seed(0)
    initial = _Mapper()  # the weights both processes started from
    moved = [not torch.equal(a, s.detach()) for a, s in zip(weights[0], initial.parameters(), strict=True)]
    assert all(moved)  # every parameter, the recurrent ones included, got process 0's gradient
