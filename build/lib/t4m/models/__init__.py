"""t4m models: egocentric encoder (timm backbone + SegFormer head), map memory, map decoder, Trans4Map.

Submodules are imported explicitly (``t4m.models.encoder``, ``t4m.models.heads``, ...); this package
imports nothing itself so that each part stays importable on its own.
"""
