"""Backbones t4m adds to timm's registry, and the helpers the encoder wraps backbones with.

Importing this package (``import t4m`` does) registers SegFormer's Mix Transformers ``mit_b0`` .. ``mit_b5``
and the FAN-ViTs ``fan_tiny_12_p16_224`` / ``fan_small_12_p16_224`` (aliases ``fan_t`` / ``fan_s``)
with ``timm.models.register_model``, so
``timm.create_model("mit_b2", features_only=True)`` works. SMNet's RGB-D RedNet
(:mod:`t4m.models.backbones.rednet`) is an encoder of its own, built by name ``rednet``.
"""

from t4m.models.backbones.fan import FAN, FAN_ARCHS
from t4m.models.backbones.mit import MIT_ARCHS, MixTransformer

__all__ = ["FAN", "FAN_ARCHS", "FAN_BACKBONES", "MIT_ARCHS", "T4M_BACKBONES", "MixTransformer"]

T4M_BACKBONES: tuple[str, ...] = tuple(MIT_ARCHS)
"""Names of the SegFormer Mix Transformers t4m registers in timm (``mit_b0`` .. ``mit_b5``)."""

FAN_BACKBONES: tuple[str, ...] = (*FAN_ARCHS, "fan_t", "fan_s")
"""Names of the FAN-ViTs t4m registers in timm (FAN-T and FAN-S, full names and the paper's short ones)."""
