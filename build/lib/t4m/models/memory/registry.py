"""Registry of allocentric memory modules: configs name a memory, code never branches on names."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from torch import nn

MemoryT = TypeVar("MemoryT", bound=type[nn.Module])

MEMORIES: dict[str, type[nn.Module]] = {}
"""Registered memory classes by name (``"gru"``, ``"bam"``, ...)."""


def register_memory(name: str) -> Callable[[MemoryT], MemoryT]:
    """Class decorator adding a memory module to :data:`MEMORIES` under ``name``.

    Raises:
        ValueError: if ``name`` is already registered.
    """

    def decorator(cls: MemoryT) -> MemoryT:
        if name in MEMORIES:
            raise ValueError(f"memory {name!r} is already registered (by {MEMORIES[name].__qualname__})")
        MEMORIES[name] = cls
        return cls

    return decorator


def list_memories() -> list[str]:
    """Names of all registered memories, sorted."""
    return sorted(MEMORIES)


def build_memory(name: str, **cfg: object) -> nn.Module:
    """Instantiate the memory registered as ``name`` with keyword arguments ``cfg``.

    Raises:
        ValueError: if no memory is registered under ``name`` (the message lists the valid names).
    """
    if name not in MEMORIES:
        raise ValueError(f"unknown memory {name!r}; valid names: {', '.join(list_memories())}")
    return MEMORIES[name](**cfg)
