"""A small Matterport3D-like dataset folder from the procedural world, in SMNet's published layout.

:func:`write_mp3d_like` turns a few generated scenes into the files real users have from SMNet's data
release (docs/data.md), so that the Matterport3D loaders,
``t4m-data check`` and the whole-floor evaluation run end to end without the real data:

- per scene ``synth{n:04d}_0`` a whole-floor map: its size from the scene's extent (at least one crop),
  ``semmap_GT_info.json`` (``dim`` [W, 1, H], ``map_world_shift``, ``y_min_value`` by SMNet's rule:
  :func:`~t4m.world.ground_truth.labelled_y_min`), ``semmap/{env}.h5``
  (``map_semantic``, the box-top labels of :func:`~t4m.world.ground_truth.topdown_labels`), a rendered tour
  ``tours/{env}.h5`` and ``observed_masks/{env}.h5`` (the floor cells its frames observe);
- for train / val scenes, training crops as SMNet's ``build_crops`` makes them: a random walk is rendered,
  its frames are projected onto the floor map, and a crop of the preset's map size is centred on the
  observed cells at integer cell offsets, clipped to the floor (``info_training_data_crops.json``
  ``dim`` = [min_y, max_y, min_x, max_x], max inclusive). Crop files ``smnet_training_data/{env}_{k}.h5``
  hold ``rgb``, ``depth``, ``sensor_positions``, ``sensor_rotations``, ``semantic`` (per-pixel labels, as
  the tours), ``projection_indices`` (world points of every pixel) and ``masks_outliers`` (no depth); the
  crop's ground truth is the floor ground truth's slice (``smnet_training_data_semmap.h5`` / ``.json``);
  the maxH files
  ``smnet_training_data_maxHIndices_{split}/{env}_{k}.h5`` follow the published rules
  (:func:`published_maxh`);
- ``envs_splits.json`` with the synthetic scenes, and t4m's ``t4m_fixture.json`` (what was written, for
  :func:`mp3d_like_is_complete`).

Every file is written through :mod:`t4m.layout`, the writer the mesh builders (:mod:`t4m.render`) use too;
its crops' precomputed indices equal the online projection of a loaded sample exactly
(:mod:`t4m.layout.crops`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import torch

from t4m.layout import (
    CROP_INFO_FILE,
    CROPS_DIR,
    FLOOR_INFO_FILE,
    FLOOR_SEMMAP_DIR,
    MAXH_PREFIX,
    OBSERVED_DIR,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    SPLITS,
    SPLITS_INFO_FILE,
    TOURS_DIR,
    CropRecord,
    scene_file,
    write_crop,
    write_floor_semmap,
    write_index,
    write_json,
    write_tour,
)
from t4m.world.build import SPLIT_SCENE_OFFSETS, generate_crop, scene_generator
from t4m.world.ground_truth import labelled_y_min, topdown_labels
from t4m.world.presets import WorldPreset, get_preset
from t4m.world.raycast import render
from t4m.world.scene import Scene, generate_scene
from t4m.world.trajectory import random_walk

__all__ = [
    "FIXTURE_FILE",
    "FIXTURE_FORMAT",
    "env_names",
    "floor_geometry",
    "mp3d_like_is_complete",
    "write_mp3d_like",
]

FIXTURE_FORMAT = "t4m-mp3d-like/2"
"""Version 2 adds the frames' ``semantic`` labels to crops and tours (older folders are rewritten)."""
FIXTURE_FILE = "t4m_fixture.json"
"""t4m's record of what :func:`write_mp3d_like` wrote (the published layout has no such file)."""
DEFAULT_ENVS = {"train": 1, "val": 1, "test": 1}
FLOOR_MARGIN = 0.25
"""Metres of empty floor map around the scene's walls."""
SHIFT_OFFSET = 0.00317
"""Metres added to a floor's world shift (a multiple of 5 mm before): the generated walls and rooms lie on a
5 cm grid, and a cell border on one of their faces would put a whole wall of points on a rounding tie (real
scans have no such grid). With the offset every cell border (shift + (k + 1/2) * res, res = 2 or 5 cm) is
at least 1.3 mm from any 5 mm multiple."""
_SHIFT_GRID = 0.005
_TOUR_STEP, _TOUR_TURN, _TOUR_TURN_PROB = 0.3, math.radians(30.0), 0.3
"""Tours stride further than crop walks so that a few frames see much of the floor."""
_FLOOR_DIRS = (FLOOR_SEMMAP_DIR, OBSERVED_DIR, TOURS_DIR)


def env_names(envs: Mapping[str, int]) -> dict[str, list[str]]:
    """Scene names ``synth{n:04d}_0`` per split; scene numbers as :mod:`t4m.world.build` numbers them, so
    splits never share scenes."""
    out = {}
    for split, count in envs.items():
        if split not in SPLIT_SCENE_OFFSETS:
            raise ValueError(f"unknown split {split!r} in envs; choose from {sorted(SPLIT_SCENE_OFFSETS)}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ValueError(f"envs[{split!r}] must be a number of scenes >= 0, got {count!r}")
        first, end = SPLIT_SCENE_OFFSETS[split]
        if first + count > end:
            raise ValueError(f"split {split!r} has at most {end - first} scenes, asked for {count}")
        out[split] = [f"synth{first + i:04d}_0" for i in range(count)]
    return out


def floor_geometry(
    scene: Scene, resolution: float, min_size: Sequence[int], margin: float = FLOOR_MARGIN
) -> tuple[tuple[float, float, float], tuple[int, int]]:
    """World shift and size of a whole-floor map holding the scene (and at least one crop).

    Args:
        scene: the scene (its non-ceiling boxes give the extent).
        resolution: metres per cell.
        min_size: ``(Hm, Wm)`` smallest map, cells (a crop must fit in the floor).
        margin: metres of map around the scene's extent.

    Returns:
        ``map_world_shift`` ``(x, 0, z)`` metres (5 decimals like the published files, off the scene's grid
        by :data:`SHIFT_OFFSET`) and ``(H, W)`` cells; the scene's extent is centred in the map.
    """
    keep = ~scene.ceiling
    lo = scene.lo[keep].to(torch.float64).amin(dim=0)
    hi = scene.hi[keep].to(torch.float64).amax(dim=0)
    shift, size = [], []
    for axis, smallest in ((0, int(min_size[1])), (2, int(min_size[0]))):
        extent = float(hi[axis] - lo[axis]) + 2.0 * margin
        cells = max(math.ceil(extent / resolution) + 2, smallest)
        centre = float(hi[axis] + lo[axis]) / 2.0
        corner = round((centre - (cells - 1) * resolution / 2.0) / _SHIFT_GRID) * _SHIFT_GRID
        shift.append(round(corner + SHIFT_OFFSET, 5))
        size.append(cells)
    return (shift[0], 0.0, shift[1]), (size[1], size[0])


def _write_scene(
    staging: Path,
    split: str,
    env: str,
    scene: Scene,
    generator: torch.Generator,
    spec: WorldPreset,
    crops_per_env: int,
    tour_frames: int,
) -> tuple[dict, list[CropRecord]]:
    """Write one scene's floor files (and crops for train / val); return its floor info and crop records."""
    res = spec.resolution
    intrinsics = spec.intrinsics()
    shift, floor_size = floor_geometry(scene, res, spec.map_size)
    shift64 = torch.tensor(shift, dtype=torch.float64)
    floor_semmap = topdown_labels(scene, shift64, floor_size, res)
    write_floor_semmap(staging, env, floor_semmap)

    walk = random_walk(
        scene, tour_frames, generator, step=_TOUR_STEP, turn=_TOUR_TURN, turn_prob=_TOUR_TURN_PROB
    )
    frames = render(
        scene, walk.pose, intrinsics, spec.height, spec.width, generator,
        tile=spec.tile, pairs_per_chunk=spec.pairs_per_chunk,
    )  # fmt: skip
    chunks = [(frames.rgb, frames.depth, walk.pose, frames.label)]
    write_tour(staging, env, chunks, intrinsics, shift, floor_size, res)
    centre = [shift[0] + (floor_size[1] - 1) * res / 2.0, 0.0, shift[2] + (floor_size[0] - 1) * res / 2.0]
    info = {
        "dim": [floor_size[1], 1, floor_size[0]],
        "central_pos": [round(c, 5) for c in centre],
        "map_world_shift": list(shift),
        "y_min_value": labelled_y_min(scene, shift64, floor_size, res),
    }
    records = []
    if split in ("train", "val"):
        for k in range(crops_per_env):
            walk = generate_crop(scene, spec, generator, f"{env}_{k}")  # a rendered walk seeing furniture
            records.append(
                write_crop(
                    staging,
                    split,
                    walk.name,
                    walk.rgb,
                    walk.depth,
                    walk.pose,
                    walk.intrinsics,
                    shift,
                    floor_semmap,
                    res,
                    spec.map_size,
                    semantic=walk.label,
                )
            )
    return info, records


def _fixture_record(
    preset: str,
    envs: Mapping[str, int],
    crops_per_env: int,
    tour_frames: int,
    seed: int,
    crop_frames: int | None,
) -> dict:
    return {
        "format": FIXTURE_FORMAT,
        "preset": preset,
        "envs": {split: int(envs[split]) for split in SPLITS if split in envs},
        "crops_per_env": int(crops_per_env),
        "tour_frames": int(tour_frames),
        "seed": int(seed),
        "crop_frames": None if crop_frames is None else int(crop_frames),
    }


def write_mp3d_like(
    root: str | Path,
    preset: str = "tiny",
    envs: Mapping[str, int] | None = None,
    crops_per_env: int = 2,
    tour_frames: int = 12,
    seed: int = 0,
    *,
    crop_frames: int | None = None,
    num_threads: int | None = 1,
) -> Path:
    """Write a Matterport3D-like dataset folder (SMNet's layout, module docstring) from generated scenes.

    Args:
        root: output folder; it must be empty, absent, or a folder this function wrote before (it is
            replaced as a whole, once the new one is complete).
        preset: world preset (``tiny``: 96x128 frames, 100x100 crops of 5 cm; ``paper``: 480x640, 250x250
            of 2 cm) giving image size, camera, crop size and resolution.
        envs: scenes per split (default one each of train, val, test).
        crops_per_env: training crops per train / val scene.
        tour_frames: frames of each scene's whole-floor tour.
        seed: world seed; the same arguments give the same files.
        crop_frames: frames per crop (default: the preset's, 4 for tiny, 20 for paper).
        num_threads: torch CPU threads while writing (restored afterwards; None keeps the setting).

    Returns:
        ``root``.
    """
    spec = get_preset(preset)
    if spec.camera != "pinhole" or spec.views != 1:
        raise ValueError(
            f"the Matterport3D-like fixture is rendered by SMNet's pinhole camera, one frame per waypoint; "
            f"preset {spec.name!r} is not such a preset: use tiny or paper"
        )
    envs = dict(DEFAULT_ENVS if envs is None else envs)
    names = env_names(envs)
    for value, what in ((crops_per_env, "crops_per_env"), (tour_frames, "tour_frames")):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{what} must be a positive int, got {value!r}")
    if crop_frames is not None:
        if isinstance(crop_frames, bool) or not isinstance(crop_frames, int) or crop_frames < 1:
            raise ValueError(f"crop_frames must be a positive int or None, got {crop_frames!r}")
        spec = replace(spec, num_frames=crop_frames)
    root = Path(root)
    if root.exists() and any(root.iterdir()) and not (root / FIXTURE_FILE).is_file():
        raise FileExistsError(
            f"{root} holds files that write_mp3d_like did not write; choose an empty or new folder."
        )
    root.parent.mkdir(parents=True, exist_ok=True)
    threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    staging = Path(tempfile.mkdtemp(prefix=f".{root.name}.staging-", dir=root.parent))
    try:
        floors: dict[str, dict] = {}
        records: list[CropRecord] = []
        for split, split_envs in names.items():
            first = SPLIT_SCENE_OFFSETS[split][0]
            for i, env in enumerate(split_envs):
                generator = scene_generator(seed, first + i)
                scene = generate_scene(generator)
                floors[env], env_records = _write_scene(
                    staging, split, env, scene, generator, spec, crops_per_env, tour_frames
                )
                records.extend(env_records)
        for split in ("train", "val"):  # the published layout has the folders even when empty
            if names.get(split):
                (staging / f"{MAXH_PREFIX}{split}").mkdir(exist_ok=True)
        (staging / CROPS_DIR).mkdir(exist_ok=True)
        write_index(staging, records, floors, names, spec.map_size)
        record = _fixture_record(spec.name, envs, crops_per_env, tour_frames, seed, crop_frames)
        write_json(staging / FIXTURE_FILE, record)
        if root.exists():
            shutil.rmtree(root)
        os.replace(staging, root)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        torch.set_num_threads(threads)
    return root


def mp3d_like_is_complete(
    root: str | Path,
    preset: str = "tiny",
    envs: Mapping[str, int] | None = None,
    crops_per_env: int = 2,
    tour_frames: int = 12,
    seed: int = 0,
    crop_frames: int | None = None,
) -> bool:
    """Whether ``root`` holds what :func:`write_mp3d_like` writes for these arguments."""
    root = Path(root)
    try:
        record = json.loads((root / FIXTURE_FILE).read_text())
        index = json.loads((root / SEMMAP_INDEX_FILE).read_text())
    except (OSError, ValueError):
        return False
    envs = dict(DEFAULT_ENVS if envs is None else envs)
    if record != _fixture_record(preset, envs, crops_per_env, tour_frames, seed, crop_frames):
        return False
    scenes = [env for split_envs in env_names(envs).values() for env in split_envs]
    needed = [root / name for name in (SEMMAP_FILE, FLOOR_INFO_FILE, SPLITS_INFO_FILE, CROP_INFO_FILE)]
    needed += [scene_file(root, folder, env) for env in scenes for folder in _FLOOR_DIRS]
    needed += [root / CROPS_DIR / file for file in index]
    return all(path.is_file() for path in needed)
