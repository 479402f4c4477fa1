"""Whole-floor files (ground truth, test tours, observed masks) and the dataset's index files.

The writers of the files that :class:`t4m.data.tours.WholeFloorTours` and the Matterport3D data modules read,
shared by the procedural fixture (:mod:`t4m.world.mp3d_like`) and the mesh builders (:mod:`t4m.render.build`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import torch

from t4m.constants import CEILING_MARGIN
from t4m.geometry import project_to_map
from t4m.layout.crops import CropRecord, stored_intrinsics
from t4m.layout.names import (
    CROP_INFO_FILE,
    FLOOR_INFO_FILE,
    FLOOR_SEMMAP_DIR,
    OBSERVED_DIR,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    SPLITS,
    SPLITS_INFO_FILE,
    TOURS_DIR,
    scene_file,
)
from t4m.layout.schema import FLOOR, MAP_SEMANTIC, OBSERVED_MAP
from t4m.layout.writer import FramesWriter, write_h5, write_json, write_semmaps

__all__ = ["write_floor_semmap", "write_index", "write_tour"]


def write_floor_semmap(root: str | Path, env: str, semmap: torch.Tensor, **maps: np.ndarray) -> None:
    """``semmap/{env}.h5``: ``map_semantic`` (H, W) int32 plus further maps of the declared
    :data:`~t4m.layout.schema.FLOOR` record (e.g. ``map_instance``), each stored with its dtype."""
    datasets = {MAP_SEMANTIC.key: MAP_SEMANTIC.stored(semmap.numpy())}
    datasets.update({key: FLOOR[key].stored(value) for key, value in maps.items()})
    write_h5(scene_file(root, FLOOR_SEMMAP_DIR, env), datasets)


def write_tour(
    root: str | Path,
    env: str,
    chunks: Iterable[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]],
    intrinsics: torch.Tensor,
    floor_shift: Sequence[float],
    floor_size: Sequence[int],
    resolution: float,
    *,
    attrs: Mapping[str, object] | None = None,
    ceiling_margin: float = CEILING_MARGIN,
) -> torch.Tensor:
    """Write a scene's whole-floor tour and the floor cells it observes, chunk by chunk.

    Files: ``tours/{env}.h5`` (the per-frame datasets of a crop file, ``intrinsics`` unless SMNet's preset,
    ``semantic`` when the chunks carry labels) and ``observed_masks/{env}.h5`` (``observed_map``: the
    floor cells the stored frames project onto).

    Args:
        root: dataset folder.
        env: scene name.
        chunks: ``(rgb (t, H, W, 3) uint8, depth (t, H, W) metres, pose (t, 4, 4), semantic (t, H, W) or
            None)`` in tour order.
        intrinsics: ``(3, 3)`` pixels of the frames' projection (and of the file).
        floor_shift: ``map_world_shift`` metres of the floor map.
        floor_size: ``(H, W)`` cells of the floor map.
        resolution: metres per cell.
        attrs: attributes of the tour file.
        ceiling_margin: metres above the camera beyond which points are outliers.

    Returns:
        ``(H, W)`` bool observed mask.
    """
    shift = torch.tensor([[float(v) for v in floor_shift]], dtype=torch.float32)
    size = (int(floor_size[0]), int(floor_size[1]))
    observed = torch.zeros(size, dtype=torch.bool)
    path = scene_file(root, TOURS_DIR, env)
    with ExitStack() as stack:
        writer = None
        for rgb, depth, pose, semantic in chunks:
            if writer is None:
                keep = stored_intrinsics(intrinsics, *depth.shape[-2:])
                writer = stack.enter_context(FramesWriter(path, intrinsics=keep, attrs=attrs))
            back = writer.append(rgb, depth, pose, semantic)
            projection = project_to_map(
                back["depth"][None],
                intrinsics.float(),
                back["pose"][None],
                shift,
                size,
                resolution,
                ceiling_margin,
            )
            observed |= projection.observed[0]
        if writer is None:
            raise ValueError(f"the tour of {env} has no frames")
    write_h5(scene_file(root, OBSERVED_DIR, env), {OBSERVED_MAP.key: OBSERVED_MAP.stored(observed.numpy())})
    return observed


def write_index(
    root: str | Path,
    records: Sequence[CropRecord],
    floors: Mapping[str, Mapping[str, object]],
    splits: Mapping[str, Sequence[str]],
    map_size: Sequence[int],
) -> None:
    """The dataset-wide files: ground-truth crops, their index and placement, floor geometry, scene splits.

    Args:
        root: dataset folder.
        records: the written crops (any order; rows are sorted by name).
        floors: ``semmap_GT_info.json`` entries per scene.
        splits: scene names per split (``envs_splits.json``; ``envs`` lists every scene of ``floors``).
        map_size: ``(Hm, Wm)`` crop cells (the shape of an empty ground-truth file).
    """
    rows = sorted(records, key=lambda record: record.name)
    maps = np.stack([r.semmap for r in rows]) if rows else np.zeros((0, *map_size), np.int32)
    masks = np.stack([r.observed for r in rows]) if rows else np.zeros((0, *map_size), bool)
    root = Path(root)
    write_semmaps(root / SEMMAP_FILE, maps, masks)
    write_json(root / SEMMAP_INDEX_FILE, [f"{r.name}.h5" for r in rows])
    write_json(root / CROP_INFO_FILE, {f"{r.name}.h5": {"dim": list(r.dim)} for r in rows})
    write_json(root / FLOOR_INFO_FILE, dict(floors))
    listed = {"envs": sorted(floors), **{f"{s}_envs": list(splits.get(s, [])) for s in SPLITS}}
    write_json(root / SPLITS_INFO_FILE, listed)
