"""Which process of a distributed run this is, and what every process holds (a leaf module).

Read from ``torch.distributed`` when it is called, not when an object is built: Lightning starts the
process group after the data loaders and callbacks exist (and ``ddp_spawn`` copies them into each process).
"""

from __future__ import annotations

from typing import Any, TypeVar

import torch.distributed as dist

T = TypeVar("T")


def world_and_rank() -> tuple[int, int]:
    """``(processes, this process's rank)`` of the running process group; ``(1, 0)`` without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_world_size(), dist.get_rank()
    return 1, 0


def gather_from_ranks(value: T) -> list[T]:
    """Every process's ``value`` (picklable), in rank order; ``[value]`` without a process group.

    A collective: every process must call it at the same point.
    """
    world, _ = world_and_rank()
    if world == 1:
        return [value]
    out: list[Any] = [None] * world
    dist.all_gather_object(out, value)
    return out
