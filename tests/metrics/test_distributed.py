"""Map metrics reduce across processes: the metric over split data equals the metric over all of it."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from t4m.metrics import BoundaryF1, MapMetrics


def _maps(seed: int, n: int = 4, size: int = 40) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Blocky random maps: (n, size, size) pred, target (13 labels) and observed mask."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.randint(0, 13, (n, size // 8, size // 8), generator=g)
    target = coarse.repeat_interleave(8, 1).repeat_interleave(8, 2)
    flip = torch.rand(n, size, size, generator=g) < 0.2
    pred = torch.where(flip, torch.randint(0, 13, (n, size, size), generator=g), target)
    observed = torch.rand(n, size, size, generator=g) < 0.8
    return pred, target, observed


def _metrics() -> list:
    return [MapMetrics(), MapMetrics(exclude_labels=(5,)), BoundaryF1(), BoundaryF1(exclude_labels=(5,))]


def _worker(rank: int, world_size: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world_size)
    pred, target, observed = _maps(0)
    part = slice(rank * 2, rank * 2 + 2)  # each process sees two of the four maps
    results = []
    for metric in _metrics():
        metric.update(pred[part], target[part], observed[part])
        results.append(metric.compute())
    torch.save(results, Path(out) / f"rank{rank}.pt")
    dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_equal_one_process_over_all_data(tmp_path: Path) -> None:
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    pred, target, observed = _maps(0)
    expected = []
    for metric in _metrics():
        metric.update(pred, target, observed)
        expected.append(metric.compute())
    half = MapMetrics()
    half.update(pred[:2], target[:2], observed[:2])
    assert not torch.equal(half.compute()["confusion"], expected[0]["confusion"])  # the split matters
    for rank in (0, 1):
        got = torch.load(tmp_path / f"rank{rank}.pt")
        for want, have in zip(expected, got, strict=True):
            assert want.keys() == have.keys()
            for key in want:
                torch.testing.assert_close(have[key], want[key], equal_nan=True, msg=key)
