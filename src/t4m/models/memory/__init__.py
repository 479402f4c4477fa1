"""Allocentric memories: egocentric features (B, T, C, h, w) + winning pixels -> (B, out_channels, Hm, Wm).

Memories are looked up by name in :data:`MEMORIES` (``build_memory("bam", in_channels=64)``): ``gru``
(SMNet), the Table 5 rows ``gru_conv``, ``gru_2cells``, ``bigru_concat``, ``bigru_gmlp_concat``,
``bigru_gmlp_conv``, ``bigru_2cells_conv``, ``bam``, SMNet's ``lstm`` and ``replace`` updates, and ``cell``
(any cell class called as ``cell(x, h) -> h``, run with autograd: :mod:`t4m.models.memory.cell`).
Whole-tour streaming inference: :func:`t4m.models.memory.stream.stream_memory`.
"""

from t4m.models.memory import bam as _bam  # noqa: F401  (registers "bigru_concat", "bigru_2cells_conv", "bam")
from t4m.models.memory import cell as _cell  # noqa: F401  (registers "cell")
from t4m.models.memory import gmlp as _gmlp  # noqa: F401  (registers "bigru_gmlp_concat", "bigru_gmlp_conv")
from t4m.models.memory import gru as _gru  # noqa: F401  (registers "gru", "gru_conv", "gru_2cells")
from t4m.models.memory import lstm as _lstm  # noqa: F401  (registers "lstm")
from t4m.models.memory import replace as _replace  # noqa: F401  (registers "replace")
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.registry import MEMORIES, build_memory, list_memories, register_memory

__all__ = ["MEMORIES", "AllocentricMemory", "build_memory", "list_memories", "register_memory"]
