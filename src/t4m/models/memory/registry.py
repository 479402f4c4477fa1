"""Registry of allocentric memory modules: configs name a memory, code never branches on names."""

from __future__ import annotations

from t4m.models.registry import Registry

_REGISTRY = Registry("memory")

MEMORIES = _REGISTRY.classes
"""Registered memory classes by name (``"gru"``, ``"bam"``, ...)."""

register_memory = _REGISTRY.register
"""Class decorator adding a memory module to :data:`MEMORIES` under a name (ValueError if taken)."""

list_memories = _REGISTRY.names
"""Names of all registered memories, sorted."""

build_memory = _REGISTRY.build
"""``build_memory(name, **cfg)``: instantiate the memory registered as ``name`` (ValueError if unknown, with
the valid names)."""
