"""A small Matterport3D-like dataset folder from the procedural world, in SMNet's published layout.

:func:`write_mp3d_like` turns a few generated scenes into the files real users have from SMNet's data
release (README, "Matterport3D and Replica"), so that the Matterport3D loaders,
``t4m-data check`` and the whole-floor evaluation run end to end without the real data:

- per scene ``synth{n:04d}_0`` a whole-floor map: its size from the scene's extent (at least one crop),
  ``semmap_GT_info.json`` (``dim`` [W, 1, H], ``map_world_shift``, ``y_min_value``), ``semmap/{env}.h5``
  (``map_semantic``, the box-top labels of :func:`~t4m.world.topdown.topdown_labels`), a rendered tour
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

Exactness: every world point is computed from the STORED (float32, depth / 10) frames, read back with the
same reader the loaders use (:func:`t4m.data.smnet.read_frames`), with :mod:`t4m.geometry`; the crop's
world shift comes from :func:`t4m.data.mp3d.floor_crop_shift` like the loader's. The precomputed indices
therefore equal the online projection of a loaded sample exactly.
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

import h5py
import numpy as np
import torch

from t4m.constants import CEILING_MARGIN
from t4m.data.mp3d import CROP_INFO_FILE, MAXH_PREFIX, TOURS_DIR, floor_crop_shift
from t4m.data.reference import FLOOR_INFO_FILE, SPLITS, SPLITS_INFO_FILE
from t4m.data.smnet import file_intrinsics, read_frames
from t4m.geometry import depth_to_world_points, project_to_map, smnet_intrinsics, world_to_cells
from t4m.world.build import SPLIT_SCENE_OFFSETS, generate_crop, scene_generator
from t4m.world.presets import WorldPreset, get_preset
from t4m.world.raycast import render
from t4m.world.scene import Scene, generate_scene
from t4m.world.topdown import topdown_labels
from t4m.world.trajectory import random_walk
from t4m.world.writer import CROP_DIR, SEMMAP_FILE, SEMMAP_INDEX, encode_frames, write_json, write_semmaps

__all__ = [
    "FIXTURE_FILE",
    "FIXTURE_FORMAT",
    "env_names",
    "floor_geometry",
    "mp3d_like_is_complete",
    "place_crop",
    "published_maxh",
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


def place_crop(observed: torch.Tensor, crop_size: Sequence[int]) -> tuple[int, int, int, int]:
    """Where a crop goes in its floor map: centred on the observed cells, clipped to the floor.

    Args:
        observed: ``(H, W)`` bool floor cells the crop's frames observe.
        crop_size: ``(Hm, Wm)`` cells, at most ``(H, W)``.

    Returns:
        ``(min_y, max_y, min_x, max_x)`` cells, max inclusive (``info_training_data_crops.json``'s ``dim``).
    """
    height, width = observed.shape
    rows, cols = int(crop_size[0]), int(crop_size[1])
    if rows > height or cols > width:
        raise ValueError(f"a {rows}x{cols} crop does not fit a {height}x{width} floor map")
    ys, xs = torch.nonzero(observed, as_tuple=True)
    centre_y = float(ys.double().mean()) if ys.numel() else (height - 1) / 2.0
    centre_x = float(xs.double().mean()) if xs.numel() else (width - 1) / 2.0
    min_y = min(max(math.floor(round(centre_y) - rows / 2.0 + 0.5), 0), height - rows)
    min_x = min(max(math.floor(round(centre_x) - cols / 2.0 + 0.5), 0), width - cols)
    return min_y, min_y + rows - 1, min_x, min_x + cols - 1


def published_maxh(
    points: torch.Tensor,
    depth: torch.Tensor,
    camera_y: torch.Tensor,
    world_shift: torch.Tensor,
    map_size: Sequence[int],
    resolution: float,
    ceiling_margin: float = CEILING_MARGIN,
) -> tuple[torch.Tensor, torch.Tensor]:
    """SMNet's maxH indices of a crop: per frame and cell, the rank of the highest inlier pixel.

    The published rules: a pixel's cell is its floor cell minus the crop offset; it is an outlier when it
    has no depth, falls outside the crop or lies above ``camera_y + ceiling_margin``; among a frame's inliers
    in a cell
    the greatest height ``Y`` wins (ties: the later pixel, as :func:`t4m.geometry.project_to_map`); the
    stored index is the winner's rank among the frame's inlier pixels in row-major order. One
    ``scatter_reduce`` for the heights and one for the ranks, over all frames at once.

    The cell is evaluated as ``round((X - crop_shift_x) / res)`` with ``crop_shift`` = floor shift + offset *
    res (:func:`t4m.data.mp3d.floor_crop_shift`), which equals ``round((X - floor_shift_x) / res) - min_x`` in
    exact arithmetic and is what the online projection computes in float32. SMNet's float32 evaluation
    relative to the floor lands about 2 pixels in a million in the neighbouring cell (measured on this
    fixture), enough to break bit-exact agreement with the online projection, which the fixture guarantees.

    Args:
        points: ``(T, H, W, 3)`` world points in metres (a crop file's ``projection_indices``).
        depth: ``(T, H, W)`` metres, 0 = no depth.
        camera_y: ``(T,)`` camera heights in metres (``sensor_positions[:, 1]``).
        world_shift: ``(3,)`` metres, world position of crop cell (0, 0).
        map_size: ``(Hm, Wm)`` crop cells.
        resolution: metres per cell.
        ceiling_margin: metres above the camera beyond which points are outliers.

    Returns:
        ``indices`` ``(T, Hm * Wm)`` long (rank, -1 none) and ``masks_outliers`` ``(T, H, W)`` bool.
    """
    frames = points.shape[0]
    map_h, map_w = int(map_size[0]), int(map_size[1])
    rows, cols, inside = world_to_cells(points[None], world_shift[None], (map_h, map_w), resolution)
    height = points[..., 1]
    outliers = (depth == 0) | ~inside[0] | (height > camera_y.to(height)[:, None, None] + ceiling_margin)
    inlier = ~outliers.flatten(1)  # (T, H*W)
    rank = inlier.long().cumsum(dim=1) - 1
    cells = map_h * map_w
    dump = frames * cells  # one extra slot takes every outlier
    offsets = torch.arange(frames)[:, None] * cells
    target = torch.where(inlier, (rows[0] * map_w + cols[0]).flatten(1) + offsets, dump).flatten()
    heights = height.flatten()
    best = torch.full((dump + 1,), float("-inf"), dtype=heights.dtype)
    best = best.scatter_reduce(0, target, heights, reduce="amax", include_self=True)
    top = inlier.flatten() & (heights == best[target])
    winner = torch.full((dump + 1,), -1, dtype=torch.long)
    winner = winner.scatter_reduce(0, target, torch.where(top, rank.flatten(), -1), reduce="amax")
    return winner[:dump].view(frames, cells), outliers


# -- writing ---------------------------------------------------------------------------------------------


def _gzip() -> dict:
    return {"compression": "gzip", "compression_opts": 1}


def _write_frames(
    path: Path,
    rgb: torch.Tensor,
    depth: torch.Tensor,
    pose: torch.Tensor,
    intrinsics: torch.Tensor,
    label: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Write the per-frame datasets of a crop or tour file (``semantic``: the (T, H, W) per-pixel labels);
    return them as the loaders read them back (``rgb``, ``depth`` metres, ``pose``, ``intrinsics``, ...)."""
    stored = encode_frames(depth, pose)
    height, width = depth.shape[-2:]
    with h5py.File(path, "w") as f:
        f.create_dataset("rgb", data=rgb.numpy(), chunks=(1, height, width, 3), **_gzip())
        f.create_dataset("depth", data=stored["depth"], chunks=(1, height, width), **_gzip())
        labels = label.numpy().astype(np.uint8)
        f.create_dataset("semantic", data=labels, chunks=(1, height, width), **_gzip())
        f.create_dataset("sensor_positions", data=stored["sensor_positions"])
        f.create_dataset("sensor_rotations", data=stored["sensor_rotations"])
        if not torch.equal(intrinsics.float(), smnet_intrinsics(height, width)):
            f.create_dataset("intrinsics", data=intrinsics.numpy().astype(np.float32))
    with h5py.File(path, "r") as f:
        back = read_frames(f)
        back["intrinsics"] = file_intrinsics(f, height, width)
    return back


def _write_map(path: Path, key: str, data: np.ndarray) -> None:
    with h5py.File(path, "w") as f:
        f.create_dataset(key, data=data, **_gzip())


def _write_scene(
    staging: Path,
    split: str,
    env: str,
    scene: Scene,
    generator: torch.Generator,
    spec: WorldPreset,
    crops_per_env: int,
    tour_frames: int,
) -> tuple[dict, list[tuple[str, dict, np.ndarray, np.ndarray]]]:
    """Write one scene's floor files (and crops for train / val); return its floor info and crop rows."""
    res = spec.resolution
    intrinsics = spec.intrinsics()
    shift, floor_size = floor_geometry(scene, res, spec.map_size)
    floor_shift = torch.tensor(shift, dtype=torch.float32)
    floor_semmap = topdown_labels(scene, torch.tensor(shift, dtype=torch.float64), floor_size, res)
    _write_map(staging / "semmap" / f"{env}.h5", "map_semantic", floor_semmap.numpy().astype(np.int32))

    walk = random_walk(
        scene, tour_frames, generator, step=_TOUR_STEP, turn=_TOUR_TURN, turn_prob=_TOUR_TURN_PROB
    )
    frames = render(
        scene, walk.pose, intrinsics, spec.height, spec.width, generator,
        tile=spec.tile, pairs_per_chunk=spec.pairs_per_chunk,
    )  # fmt: skip
    tour = _write_frames(
        staging / TOURS_DIR / f"{env}.h5", frames.rgb, frames.depth, walk.pose, intrinsics, frames.label
    )
    observed = project_to_map(
        tour["depth"][None], tour["intrinsics"], tour["pose"][None], floor_shift[None], floor_size, res
    ).observed[0]
    _write_map(staging / "observed_masks" / f"{env}.h5", "observed_map", observed.numpy())
    centre = [shift[0] + (floor_size[1] - 1) * res / 2.0, 0.0, shift[2] + (floor_size[0] - 1) * res / 2.0]
    info = {
        "dim": [floor_size[1], 1, floor_size[0]],
        "central_pos": [round(c, 5) for c in centre],
        "map_world_shift": list(shift),
        "y_min_value": 0.0,
    }

    rows = []
    if split in ("train", "val"):
        for k in range(crops_per_env):
            rows.append(
                _write_crop(staging, split, f"{env}_{k}", scene, generator, spec, shift, floor_semmap)
            )
    return info, rows


def _write_crop(
    staging: Path,
    split: str,
    name: str,
    scene: Scene,
    generator: torch.Generator,
    spec: WorldPreset,
    shift: tuple[float, float, float],
    floor_semmap: torch.Tensor,
) -> tuple[str, dict, np.ndarray, np.ndarray]:
    res, map_size = spec.resolution, spec.map_size
    walk = generate_crop(scene, spec, generator, name)  # a rendered walk that sees some furniture
    path = staging / CROP_DIR / f"{name}.h5"
    crop = _write_frames(path, walk.rgb, walk.depth, walk.pose, walk.intrinsics, walk.label)
    depth, pose, intrinsics = crop["depth"], crop["pose"], crop["intrinsics"]

    floor_shift = torch.tensor(shift, dtype=torch.float32)
    on_floor = project_to_map(depth[None], intrinsics, pose[None], floor_shift[None], floor_semmap.shape, res)
    dim = place_crop(on_floor.observed[0], map_size)
    min_y, max_y, min_x, max_x = dim
    points = depth_to_world_points(depth[None], intrinsics, pose[None])[0]
    with h5py.File(path, "a") as f:
        height, width = depth.shape[-2:]
        f.create_dataset("projection_indices", data=points.numpy(), chunks=(1, height, width, 3), **_gzip())
        f.create_dataset("masks_outliers", data=(depth == 0).numpy(), chunks=(1, height, width), **_gzip())

    crop_shift = floor_crop_shift(shift, min_y, min_x, res)
    indices, outliers = published_maxh(points, depth, pose[:, 1, 3], crop_shift, map_size, res)
    with h5py.File(staging / f"{MAXH_PREFIX}{split}" / f"{name}.h5", "w") as f:
        f.create_dataset("indices", data=indices.numpy().astype(np.int32), **_gzip())
        f.create_dataset("masks_outliers", data=outliers.numpy(), chunks=(1, height, width), **_gzip())
    semmap = floor_semmap[min_y : max_y + 1, min_x : max_x + 1].numpy().astype(np.int32)
    observed = (indices >= 0).any(dim=0).view(map_size).numpy()
    return name, {"dim": [min_y, max_y, min_x, max_x]}, semmap, observed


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
        for folder in ("semmap", "observed_masks", TOURS_DIR, CROP_DIR):
            (staging / folder).mkdir()
        for split in ("train", "val"):
            if names.get(split):
                (staging / f"{MAXH_PREFIX}{split}").mkdir()
        floors: dict[str, dict] = {}
        rows: list[tuple[str, dict, np.ndarray, np.ndarray]] = []
        for split, split_envs in names.items():
            first = SPLIT_SCENE_OFFSETS[split][0]
            for i, env in enumerate(split_envs):
                generator = scene_generator(seed, first + i)
                scene = generate_scene(generator)
                floors[env], env_rows = _write_scene(
                    staging, split, env, scene, generator, spec, crops_per_env, tour_frames
                )
                rows.extend(env_rows)
        rows.sort(key=lambda row: row[0])
        map_size = spec.map_size
        maps = np.stack([row[2] for row in rows]) if rows else np.zeros((0, *map_size), np.int32)
        masks = np.stack([row[3] for row in rows]) if rows else np.zeros((0, *map_size), bool)
        write_semmaps(staging / SEMMAP_FILE, maps, masks)
        write_json(staging / SEMMAP_INDEX, [f"{row[0]}.h5" for row in rows])
        write_json(staging / CROP_INFO_FILE, {f"{row[0]}.h5": row[1] for row in rows})
        write_json(staging / FLOOR_INFO_FILE, floors)
        splits = {"envs": sorted(floors), **{f"{s}_envs": names.get(s, []) for s in SPLITS}}
        write_json(staging / SPLITS_INFO_FILE, splits)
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
        index = json.loads((root / SEMMAP_INDEX).read_text())
    except (OSError, ValueError):
        return False
    envs = dict(DEFAULT_ENVS if envs is None else envs)
    if record != _fixture_record(preset, envs, crops_per_env, tour_frames, seed, crop_frames):
        return False
    scenes = [env for split_envs in env_names(envs).values() for env in split_envs]
    needed = [root / SEMMAP_FILE, root / FLOOR_INFO_FILE, root / SPLITS_INFO_FILE, root / CROP_INFO_FILE]
    needed += [
        root / folder / f"{env}.h5" for env in scenes for folder in ("semmap", "observed_masks", TOURS_DIR)
    ]
    needed += [root / CROP_DIR / file for file in index]
    return all(path.is_file() for path in needed)
