"""Presets of the generated dataset: frame count, image size, camera and map crop."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch

from t4m.geometry import SMNET_VFOV, intrinsics_from_fov

__all__ = ["PRESETS", "WorldPreset", "get_preset"]


@dataclass(frozen=True)
class WorldPreset:
    """Everything that fixes the shape of a generated dataset.

    Attributes:
        name: preset name (``"tiny"``, ``"paper"``).
        num_frames: frames T per crop.
        height: image height H in pixels.
        width: image width W in pixels.
        vfov: vertical field of view in radians (SMNet: 67.5 deg; hfov = (W / H) * vfov).
        map_size: ``(Hm, Wm)`` cells of a crop.
        resolution: metres per map cell.
        crops_per_scene: crops (walks) generated in each scene.
        sizes: default number of crops per split.
        tile: side in pixels of the image tiles that are ray-cast together (per-tile box culling).
        pairs_per_chunk: ray-box pairs per ray-casting chunk (memory bound).
    """

    name: str
    num_frames: int
    height: int
    width: int
    vfov: float
    map_size: tuple[int, int]
    resolution: float
    crops_per_scene: int = 4
    sizes: dict[str, int] = field(default_factory=dict)
    tile: int = 32
    pairs_per_chunk: int = 1 << 21

    def intrinsics(self) -> torch.Tensor:
        """``(3, 3)`` float32 pinhole matrix of the preset's camera, pixels."""
        return intrinsics_from_fov(self.height, self.width, self.vfov, dtype=torch.float32)

    def to_dict(self) -> dict:
        """JSON-friendly description (vfov also in degrees)."""
        out = asdict(self)
        out["map_size"] = list(self.map_size)
        out["vfov_degrees"] = math.degrees(self.vfov)
        return out


PRESETS: dict[str, WorldPreset] = {
    "tiny": WorldPreset(
        name="tiny",
        num_frames=4,
        height=96,
        width=128,
        vfov=SMNET_VFOV,
        map_size=(100, 100),
        resolution=0.05,
        sizes={"train": 160, "val": 32},
    ),
    "paper": WorldPreset(
        name="paper",
        num_frames=20,
        height=480,
        width=640,
        vfov=SMNET_VFOV,
        map_size=(250, 250),
        resolution=0.02,
        sizes={"train": 800, "val": 160},
        tile=64,
    ),
}
"""Built-in presets. ``paper`` matches SMNet's files (20 frames of 480x640, 250x250 cells of 2 cm)."""


def get_preset(preset: str | WorldPreset) -> WorldPreset:
    """Look up a preset by name (a :class:`WorldPreset` passes through)."""
    if isinstance(preset, WorldPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown world preset {preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[preset]
