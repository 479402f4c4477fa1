"""Presets of the generated dataset: frame count, image size, camera and map crop.

Besides SMNet-like pinhole frames (``tiny``, ``paper``) the world renders 360-degree panoramas
(``tiny_pano``: one equirectangular frame per waypoint of the walk, :mod:`t4m.geometry.equirect`) and, for
comparison at equal pixels, four narrow pinhole frames per waypoint turned by 90 degrees (``tiny_narrow``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch

from t4m.geometry import SMNET_VFOV, check_camera, intrinsics_from_fov

__all__ = ["PRESETS", "WorldPreset", "get_preset"]


@dataclass(frozen=True)
class WorldPreset:
    """Everything that fixes the shape of a generated dataset.

    Attributes:
        name: preset name (``"tiny"``, ``"paper"``, ``"tiny_pano"``, ``"tiny_narrow"``).
        num_frames: frames T per crop (``views`` per waypoint of the walk).
        height: image height H in pixels.
        width: image width W in pixels.
        vfov: vertical field of view in radians (SMNet: 67.5 deg; hfov = (W / H) * vfov; pi for panoramas).
        map_size: ``(Hm, Wm)`` cells of a crop.
        resolution: metres per map cell.
        crops_per_scene: crops (walks) generated in each scene.
        sizes: default number of crops per split.
        tile: side in pixels of the image tiles that are ray-cast together (per-tile box culling).
        pairs_per_chunk: ray-box pairs per ray-casting chunk (memory bound).
        camera: ``"pinhole"`` (z-depth frames) or ``"equirect"`` (360-degree panoramas of 2:1 aspect whose
            depth is the range along each pixel's ray, :mod:`t4m.geometry.equirect`).
        views: frames per waypoint: the walk has ``num_frames / views`` waypoints and at each the camera
            turns to ``views`` headings ``2 pi k / views`` apart (k = 0 first, then to the right).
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
    camera: str = "pinhole"
    views: int = 1

    def __post_init__(self) -> None:
        check_camera(self.camera)
        if self.views < 1 or self.num_frames % self.views:
            raise ValueError(
                f"preset {self.name!r}: num_frames ({self.num_frames}) must be a multiple of views "
                f"({self.views} frames per waypoint, >= 1)"
            )
        if self.camera == "equirect" and self.width != 2 * self.height:
            raise ValueError(
                f"preset {self.name!r}: a panorama covers 360 x 180 degrees, so width must be 2 * height; "
                f"got {self.height} x {self.width}"
            )

    @property
    def waypoints(self) -> int:
        """Waypoints of a crop's walk (``num_frames / views``)."""
        return self.num_frames // self.views

    def intrinsics(self) -> torch.Tensor:
        """``(3, 3)`` float32 pinhole matrix of the preset's camera, pixels. For panoramas, which no pinhole
        describes, the pixels per radian and the image centre, ``[[W / 2 pi, 0, W / 2], [0, H / pi, H / 2],
        [0, 0, 1]]``: stored in the crop files, which hold a matrix, and read by no projector."""
        if self.camera == "equirect":
            return torch.tensor(
                [
                    [self.width / (2 * math.pi), 0.0, self.width / 2],
                    [0.0, self.height / math.pi, self.height / 2],
                    [0.0, 0.0, 1.0],
                ],
                dtype=torch.float32,
            )
        return intrinsics_from_fov(self.height, self.width, self.vfov, dtype=torch.float32)

    def to_dict(self) -> dict:
        """JSON-friendly description (vfov also in degrees); ``camera`` and ``views`` only where they are not
        the pinhole's one frame per waypoint, so that a pinhole preset describes itself without them."""
        out = asdict(self)
        out["map_size"] = list(self.map_size)
        out["vfov_degrees"] = math.degrees(self.vfov)
        if self.camera == "pinhole":
            del out["camera"]
        if self.views == 1:
            del out["views"]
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
    "tiny_pano": WorldPreset(
        name="tiny_pano",
        num_frames=4,
        height=64,
        width=128,
        vfov=math.pi,
        map_size=(100, 100),
        resolution=0.05,
        sizes={"train": 160, "val": 32},
        camera="equirect",
    ),
    "tiny_narrow": WorldPreset(
        name="tiny_narrow",
        num_frames=16,
        height=32,
        width=64,
        vfov=math.radians(45.0),
        map_size=(100, 100),
        resolution=0.05,
        sizes={"train": 160, "val": 32},
        views=4,
    ),
}
"""Built-in presets. ``paper`` matches SMNet's files (20 frames of 480x640, 250x250 cells of 2 cm).
``tiny_pano`` (one 64x128 panorama per waypoint) and ``tiny_narrow`` (four 32x64 frames of 90-degree hfov per
waypoint, the same 8192 pixels) walk 4 waypoints into ``tiny``'s 100x100 cells of 5 cm."""


def get_preset(preset: str | WorldPreset) -> WorldPreset:
    """Look up a preset by name (a :class:`WorldPreset` passes through)."""
    if isinstance(preset, WorldPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown world preset {preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[preset]
