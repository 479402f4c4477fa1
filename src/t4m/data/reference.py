"""The Matterport3D reference data shipped with t4m: SMNet's scene splits and whole-floor map geometry."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class FloorMap:
    """Geometry of one scene's whole-floor map.

    Attributes:
        width, height: map size in cells (``dim`` = [W, _, H] in ``semmap_GT_info.json``).
        world_shift: (x, y, z) metres subtracted from world points before dividing by the resolution.
        y_min: lowest floor height of the scene, metres.
    """

    width: int
    height: int
    world_shift: tuple[float, float, float]
    y_min: float


def _load(name: str) -> dict:
    return json.loads(files("t4m.resources").joinpath(name).read_text())


@cache
def scene_splits() -> dict[str, tuple[str, ...]]:
    """SMNet's Matterport3D scene split: ``{"train": (...), "val": (...), "test": (...)}``, names
    ``{house}_{level}``."""
    raw = _load("envs_splits.json")
    return {split: tuple(raw[f"{split}_envs"]) for split in SPLITS}


@cache
def floor_maps() -> dict[str, FloorMap]:
    """Whole-floor map size and world shift of every scene with ground truth."""
    return {
        env: FloorMap(
            int(info["dim"][0]), int(info["dim"][2]), tuple(info["map_world_shift"]), info["y_min_value"]
        )
        for env, info in _load("semmap_GT_info.json").items()
    }


def floor_map(env: str) -> FloorMap:
    """The whole-floor map of scene ``env``; a clear error names the scenes that have one."""
    maps = floor_maps()
    if env not in maps:
        raise KeyError(
            f"no whole-floor map for scene {env!r}; {len(maps)} scenes have one, e.g. {sorted(maps)[:3]}"
        )
    return maps[env]
