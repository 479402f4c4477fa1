"""t4m: egocentric-to-allocentric semantic mapping (Trans4Map, WACV 2023).

Importing the package registers t4m's backbones (MiT-B0..B5) in timm's model registry.
"""

from t4m.models import backbones as _backbones  # noqa: F401  (registers models with timm)

__version__ = "0.1.0"
