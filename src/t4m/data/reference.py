"""The Matterport3D reference data shipped with t4m: SMNet's scene splits and whole-floor map geometry."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from pathlib import Path

from t4m.layout import FLOOR_INFO_FILE, SPLITS, SPLITS_INFO_FILE


@dataclass(frozen=True)
class FloorMap:
    """Geometry of one scene's whole-floor map.

    Attributes:
        width, height: map size in cells (``dim`` = [W, _, H] in ``semmap_GT_info.json``).
        world_shift: (x, y, z) metres subtracted from world points before dividing by the resolution.
        y_min: ``y_min_value``, metres: the lowest y of the floor's labelled object points on the map (0.0
            when none); ``map_heights`` holds ``y - y_min + 1``.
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


def parse_floor_maps(raw: Mapping, source: str = FLOOR_INFO_FILE) -> dict[str, FloorMap]:
    """``{env: FloorMap}`` of a parsed ``semmap_GT_info.json`` (``source`` names the file in errors)."""
    try:
        return {
            env: FloorMap(
                int(info["dim"][0]),
                int(info["dim"][2]),
                tuple(float(v) for v in info["map_world_shift"]),
                float(info["y_min_value"]),
            )
            for env, info in raw.items()
        }
    except (AttributeError, KeyError, IndexError, TypeError, ValueError) as err:
        raise ValueError(
            f"{source} is not in the semmap_GT_info.json layout "
            '({env: {"dim": [W, _, H], "map_world_shift": [x, y, z], "y_min_value": y}}): '
            f"{type(err).__name__}: {err}"
        ) from err


@cache
def floor_maps() -> dict[str, FloorMap]:
    """Whole-floor map size and world shift of every scene with ground truth (the package copy)."""
    return parse_floor_maps(_load(FLOOR_INFO_FILE), source=f"t4m.resources/{FLOOR_INFO_FILE}")


def _root_json(root: str | Path | None, name: str) -> tuple[object, str] | None:
    """(parsed ``{root}/{name}``, its path) when that file exists, else None (use the package copy)."""
    path = Path(root) / name if root is not None else None
    if path is None or not path.is_file():
        return None
    try:
        return json.loads(path.read_text()), str(path)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err


def read_floor_maps(root: str | Path | None = None) -> dict[str, FloorMap]:
    """The floor maps of ``{root}/semmap_GT_info.json`` when that file exists, else the package copy."""
    found = _root_json(root, FLOOR_INFO_FILE)
    return floor_maps() if found is None else parse_floor_maps(found[0], source=found[1])


def floor_map(env: str) -> FloorMap:
    """The whole-floor map of scene ``env``; a clear error names the scenes that have one."""
    maps = floor_maps()
    if env not in maps:
        raise KeyError(
            f"no whole-floor map for scene {env!r}; {len(maps)} scenes have one, e.g. {sorted(maps)[:3]}"
        )
    return maps[env]


def parse_scene_splits(raw: Mapping, source: str = SPLITS_INFO_FILE) -> dict[str, tuple[str, ...]]:
    """``{"train": (...), "val": (...), "test": (...)}`` of a parsed ``envs_splits.json`` (keys
    ``{split}_envs``; ``source`` names the file in errors). A missing split key gives an empty tuple."""
    if not isinstance(raw, Mapping):
        raise ValueError(
            f"{source} must be a JSON object with lists 'train_envs', 'val_envs' and 'test_envs', "
            f"got {type(raw).__name__}"
        )
    splits = {}
    for split in SPLITS:
        envs = raw.get(f"{split}_envs", [])
        if not isinstance(envs, list) or not all(isinstance(env, str) for env in envs):
            raise ValueError(f"{source}: '{split}_envs' must be a list of scene names like 'house_level'")
        splits[split] = tuple(envs)
    return splits


def read_scene_splits(root: str | Path | None = None) -> dict[str, tuple[str, ...]]:
    """The scene split of ``{root}/envs_splits.json`` when that file exists, else the package copy
    (:func:`scene_splits`)."""
    found = _root_json(root, SPLITS_INFO_FILE)
    return scene_splits() if found is None else parse_scene_splits(found[0], source=found[1])
