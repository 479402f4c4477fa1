"""Generate the synthetic dataset: scenes -> walks -> rendered frames -> ground-truth crops -> files.

``build_world_dataset`` writes one or more splits into a dataset root in SMNet's layout
(:mod:`t4m.world.writer`), plus ``splits.json`` (``{"train": [crop names], ...}``) and ``world.json``
(preset, seed and crop count of each finished split). A split is generated into a temporary folder first
and then moved in; ``world.json`` lists a split only once all its files are in place, so an interrupted
build is never taken for a finished one (:func:`dataset_is_complete`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np
import torch
from rich.progress import Progress

from t4m.layout import (
    CROP_SPLITS_FILE,
    CROPS_DIR,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    read_semmaps,
    write_json,
    write_semmaps,
)
from t4m.progress import progress_bar
from t4m.world.ground_truth import crop_world_shift, observed_mask, topdown_labels
from t4m.world.presets import WorldPreset, get_preset
from t4m.world.raycast import render
from t4m.world.scene import Scene, generate_scene
from t4m.world.trajectory import look_around, random_walk
from t4m.world.writer import Crop, write_crop

__all__ = [
    "SPLIT_SCENE_OFFSETS",
    "WORLD_FORMAT",
    "build_world_dataset",
    "crop_names",
    "dataset_is_complete",
    "generate_crop",
    "generate_split",
    "scene_generator",
]

WORLD_FORMAT = "t4m-world/1"
SPLIT_SCENE_OFFSETS: dict[str, tuple[int, int]] = {
    "train": (0, 8000),
    "val": (8000, 9000),
    "test": (9000, 10000),
}
"""First and end (exclusive) scene number of each split: splits never share scenes."""
_MIN_OBJECT_SHARE = 0.03
_WALK_TRIES = 4


def _scene_range(split: str) -> tuple[int, int]:
    if split not in SPLIT_SCENE_OFFSETS:
        raise ValueError(f"unknown split {split!r}; choose one of {sorted(SPLIT_SCENE_OFFSETS)}")
    return SPLIT_SCENE_OFFSETS[split]


def crop_names(preset: str | WorldPreset, split: str, num_samples: int) -> list[str]:
    """Names ``synth{scene:04d}_0_{k}`` of the first ``num_samples`` crops of a split (scene-major)."""
    spec = get_preset(preset)
    first, end = _scene_range(split)
    scenes = math.ceil(num_samples / spec.crops_per_scene)
    if first + scenes > end:
        raise ValueError(
            f"split {split!r} holds at most {(end - first) * spec.crops_per_scene} crops, "
            f"asked for {num_samples}"
        )
    return [
        f"synth{first + i // spec.crops_per_scene:04d}_0_{i % spec.crops_per_scene}"
        for i in range(num_samples)
    ]


def scene_generator(seed: int, scene_number: int) -> torch.Generator:
    """The generator of one scene (and, continued, of its walks and render noise)."""
    return torch.Generator().manual_seed(int(seed) * 1_000_003 + int(scene_number))


def generate_crop(
    scene: Scene,
    preset: WorldPreset,
    generator: torch.Generator,
    name: str,
    device: torch.device | str | None = None,
) -> Crop:
    """Walk, render and compute the ground truth of one crop.

    Walks are redrawn (up to 4 times) while fewer than 3% of the observed cells hold an object. The walk
    has ``preset.waypoints`` waypoints; the crop is placed by them and at each the camera renders
    ``preset.views`` frames (:func:`~t4m.world.trajectory.look_around`) with the preset's camera.

    Args:
        scene: the scene.
        preset: sizes of frames and map.
        generator: randomness of the walk, crop jitter and pixel noise.
        name: the crop's file stem.
        device: where to ray-cast (default CPU).

    Returns:
        A :class:`t4m.world.writer.Crop` on the CPU.
    """
    intrinsics = preset.intrinsics()
    best: Crop | None = None
    best_share = -1.0
    for _ in range(_WALK_TRIES):
        walk = random_walk(scene, preset.waypoints, generator)
        jitter = 0.1 * preset.map_size[0] * preset.resolution
        shift = crop_world_shift(
            walk.positions, walk.yaw, preset.map_size, preset.resolution, jitter=jitter, generator=generator
        )
        semmap = topdown_labels(scene, shift, preset.map_size, preset.resolution)
        pose = look_around(walk, preset.views).pose
        frames = render(
            scene,
            pose.to(device or "cpu"),
            intrinsics,
            preset.height,
            preset.width,
            generator,
            tile=preset.tile,
            pairs_per_chunk=preset.pairs_per_chunk,
            camera=preset.camera,
        )
        depth = frames.depth.cpu()
        observed = observed_mask(
            depth, pose, intrinsics, shift, preset.map_size, preset.resolution, camera=preset.camera
        )
        share = float((semmap[observed] > 0).float().mean()) if bool(observed.any()) else 0.0
        if share > best_share:
            best_share = share
            best = Crop(
                name=name,
                rgb=frames.rgb.cpu(),
                depth=depth,
                label=frames.label.cpu(),
                pose=pose,
                intrinsics=intrinsics,
                world_shift=shift,
                resolution=preset.resolution,
                semmap=semmap,
                observed=observed,
            )
        if share >= _MIN_OBJECT_SHARE:
            break
    assert best is not None
    return best


def generate_split(
    preset: str | WorldPreset,
    split: str,
    num_samples: int,
    seed: int,
    device: torch.device | str | None = None,
) -> Iterator[Crop]:
    """Yield the crops of a split in name order (deterministic for ``(preset, split, num_samples, seed)``)."""
    spec = get_preset(preset)
    names = crop_names(spec, split, num_samples)
    first, _ = _scene_range(split)
    generator: torch.Generator | None = None
    scene: Scene | None = None
    for index, name in enumerate(names):
        if index % spec.crops_per_scene == 0:
            generator = scene_generator(seed, first + index // spec.crops_per_scene)
            scene = generate_scene(generator)
        assert scene is not None and generator is not None
        yield generate_crop(scene, spec, generator, name, device)


def _read_json(path: Path, default: object) -> object:
    if not path.exists():
        return default
    return json.loads(path.read_text())


def _commit_split(
    root: Path, staging: Path, spec: WorldPreset, split: str, names: list[str], seed: int
) -> None:
    """Move a finished split from ``staging`` into ``root`` and update the index files."""
    world_path = root / "world.json"
    world = _read_json(world_path, {"format": WORLD_FORMAT, "preset": spec.to_dict(), "splits": {}})
    assert isinstance(world, dict)
    world["splits"].pop(split, None)
    write_json(world_path, world)  # the split is incomplete from here until the final write

    splits = _read_json(root / CROP_SPLITS_FILE, {})
    assert isinstance(splits, dict)
    crop_dir = root / CROPS_DIR
    crop_dir.mkdir(exist_ok=True)
    for old in splits.pop(split, []):
        (crop_dir / f"{old}.h5").unlink(missing_ok=True)
    for name in names:
        os.replace(staging / CROPS_DIR / f"{name}.h5", crop_dir / f"{name}.h5")

    index = _read_json(root / SEMMAP_INDEX_FILE, [])
    assert isinstance(index, list)
    others = {name for rows in splits.values() for name in rows} - set(names)
    keep = [i for i, file in enumerate(index) if file.removesuffix(".h5") in others]
    new_maps, new_masks = read_semmaps(staging / SEMMAP_FILE)
    if keep:
        old_maps, old_masks = read_semmaps(root / SEMMAP_FILE, keep)
        new_maps, new_masks = np.concatenate([old_maps, new_maps]), np.concatenate([old_masks, new_masks])
    files = [index[i] for i in keep] + [f"{name}.h5" for name in names]
    write_semmaps(root / SEMMAP_FILE, new_maps, new_masks)  # atomic
    write_json(root / SEMMAP_INDEX_FILE, files)

    splits[split] = names
    write_json(root / CROP_SPLITS_FILE, splits)
    world["splits"][split] = {"num_samples": len(names), "seed": int(seed)}
    write_json(world_path, world)


def _build_split(
    root: Path,
    spec: WorldPreset,
    split: str,
    num_samples: int,
    seed: int,
    progress: Progress | None,
    device: torch.device | str | None,
) -> None:
    names = crop_names(spec, split, num_samples)
    for stale in root.glob(f".staging-{split}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=f".staging-{split}-", dir=root))
    try:
        (staging / CROPS_DIR).mkdir()
        maps = np.zeros((num_samples, *spec.map_size), dtype=np.int32)
        masks = np.zeros((num_samples, *spec.map_size), dtype=bool)
        task = progress.add_task(f"{spec.name}/{split}", total=num_samples) if progress is not None else None
        for i, crop in enumerate(generate_split(spec, split, num_samples, seed, device)):
            write_crop(staging / CROPS_DIR / f"{crop.name}.h5", crop)
            maps[i], masks[i] = crop.semmap.numpy(), crop.observed.numpy()
            if progress is not None and task is not None:
                progress.advance(task)
        write_semmaps(staging / SEMMAP_FILE, maps, masks)
        _commit_split(root, staging, spec, split, names, seed)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def build_world_dataset(
    root: str | Path,
    preset: str | WorldPreset = "tiny",
    split: str | None = None,
    num_samples: int | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    sizes: Mapping[str, int] | None = None,
    device: torch.device | str | None = None,
    num_threads: int | None = 1,
) -> Path:
    """Generate splits of the synthetic dataset into ``root`` (SMNet layout plus t4m extensions).

    Args:
        root: dataset folder (created if missing). Other splits already in it are kept.
        preset: ``"tiny"``, ``"paper"`` or a :class:`WorldPreset`. A root holds one preset only.
        split: the split to build (``"train"``, ``"val"`` or ``"test"``); None builds every split of
            ``sizes`` (default: the preset's default sizes, train and val).
        num_samples: crops of ``split`` (default: the preset's default size of that split).
        seed: base seed; scenes are numbered per split so splits never share scenes.
        progress: show a rich progress bar.
        sizes: crops per split, instead of ``split`` / ``num_samples``.
        device: where to ray-cast (e.g. ``"cuda"``); None for the CPU.
        num_threads: torch CPU threads during the build (restored afterwards); None keeps the current
            setting. The ray caster runs many small tensor ops, which gain little from a second thread and
            lose much when the cores are shared.

    Returns:
        The dataset root.
    """
    spec = get_preset(preset)
    if sizes is not None and split is not None:
        raise ValueError("pass either split (with num_samples) or sizes, not both")
    if sizes is None:
        if split is None:
            sizes = dict(spec.sizes)
        else:
            count = num_samples if num_samples is not None else spec.sizes.get(split)
            if count is None:
                raise ValueError(
                    f"preset {spec.name!r} has no default size for split {split!r}; pass num_samples"
                )
            sizes = {split: count}
    for name, count in sizes.items():
        _scene_range(name)
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"number of crops of split {name!r} must be a positive int, got {count!r}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    world = _read_json(root / "world.json", None)
    if isinstance(world, dict) and world.get("preset") != spec.to_dict():
        found = world.get("preset", {}).get("name")
        raise ValueError(f"{root} holds a dataset of preset {found!r}, not {spec.name!r}; use another root")
    threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    try:
        with progress_bar(progress) as bar:
            for name, count in sizes.items():
                _build_split(root, spec, name, count, seed, bar if progress else None, device)
    finally:
        torch.set_num_threads(threads)
    return root


def dataset_is_complete(
    root: str | Path, preset: str | WorldPreset, sizes: Mapping[str, int] | None = None
) -> bool:
    """Whether ``root`` holds finished splits of ``preset``.

    Args:
        root: dataset folder.
        preset: preset name or :class:`WorldPreset`.
        sizes: required crops per split; default: the preset's default splits, any size.

    Returns:
        True when ``world.json`` names the preset, lists every required split (with the required size) and
        every crop file of those splits and its semmap row exist.
    """
    spec = get_preset(preset)
    root = Path(root)
    try:
        world = json.loads((root / "world.json").read_text())
        splits = json.loads((root / CROP_SPLITS_FILE).read_text())
        index = set(json.loads((root / SEMMAP_INDEX_FILE).read_text()))
    except (OSError, ValueError):
        return False
    if world.get("format") != WORLD_FORMAT or world.get("preset") != spec.to_dict():
        return False
    required = dict(sizes) if sizes is not None else {name: None for name in spec.sizes}
    for name, count in required.items():
        info = world.get("splits", {}).get(name)
        if info is None or (count is not None and info.get("num_samples") != count):
            return False
        names = splits.get(name, [])
        if len(names) != info.get("num_samples"):
            return False
        if any(not (root / CROPS_DIR / f"{n}.h5").is_file() or f"{n}.h5" not in index for n in names):
            return False
    return (root / SEMMAP_FILE).is_file()
