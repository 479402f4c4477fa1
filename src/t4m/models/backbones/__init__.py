"""Backbones t4m adds to timm's registry.

Importing this package (``import t4m`` does) registers SegFormer's Mix Transformers ``mit_b0`` .. ``mit_b5``
with ``timm.models.register_model``, so ``timm.create_model("mit_b2", features_only=True)`` works.
"""

from t4m.models.backbones.mit import MIT_ARCHS, MixTransformer

__all__ = ["MIT_ARCHS", "T4M_BACKBONES", "MixTransformer"]

T4M_BACKBONES: tuple[str, ...] = tuple(MIT_ARCHS)
"""Names of the timm models t4m registers (``mit_b0`` .. ``mit_b5``)."""
