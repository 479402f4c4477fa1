"""Allocentric memories: egocentric features (B, T, C, h, w) + winning pixels -> (B, 256, Hm, Wm) memory.

Memories are looked up by name in :data:`MEMORIES` (``build_memory("bam", in_channels=64)``).
"""

from t4m.models.memory import bam as _bam  # noqa: F401  (registers "bam")
from t4m.models.memory import gru as _gru  # noqa: F401  (registers "gru")
from t4m.models.memory.registry import MEMORIES, build_memory, list_memories, register_memory

__all__ = ["MEMORIES", "build_memory", "list_memories", "register_memory"]
