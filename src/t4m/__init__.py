"""t4m: egocentric-to-allocentric semantic mapping (Trans4Map, WACV 2023).

Importing the package registers t4m's backbones (MiT-B0..B5) in timm's model registry.
:func:`load_model` rebuilds a trained model from a ``t4m-train`` checkpoint; :class:`OnlineMapper` maps
with it one frame at a time.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from t4m.models import backbones as _backbones  # noqa: F401  (registers models with timm)

if TYPE_CHECKING:
    import torch

__version__ = "0.1.0"

__all__ = ["OnlineMapper", "__version__", "load_model"]


def load_model(ckpt_path: str | Path, map_location: str | torch.device = "cpu") -> torch.nn.Module:
    """The eval-mode model of a ``t4m-train`` checkpoint (see :func:`t4m.load.load_model`)."""
    from t4m.load import load_model as _load_model

    return _load_model(ckpt_path, map_location)


def __getattr__(name: str) -> object:
    """``t4m.OnlineMapper`` (:class:`t4m.online.OnlineMapper`), imported when first asked for."""
    if name == "OnlineMapper":
        from t4m.online import OnlineMapper

        return OnlineMapper
    raise AttributeError(f"module 't4m' has no attribute {name!r}")
