"""Ground-truth top-down maps from a semantic mesh, by SMNet's point-sampling rule (docs/data.md).

- Points: every face of a whitelisted object (a t4m label > 0, on the scene's level), its three corners plus
  samples every ``step`` metres along its two edges from the first corner (the grid ``v0 + i * step * e1 /
  |e1| + j * step * e2 / |e2|`` inside the triangle), float32.
- Map geometry from ``houses_dim.json``: ``sizes`` + 2 m of padding, ``map_world_shift = center - sizes /
  2`` with y set to 0, ``dim = [round(W / res), 0, round(H / res)]`` (:func:`floor_info`).
- Cells in SMNet's precision and order: ``points -= map_world_shift`` on the float32 points, then
  ``round(x / res)`` in float32 (half to even), so points on a half-cell boundary fall as in SMNet's files.
  Points outside the map are dropped; ``y_min_value`` is the lowest y of the points left (0 when none).
- The highest point of a cell gives its label (``map_semantic``), object id (``map_instance``, -1 none)
  and height ``y - y_min_value + 1`` (``map_heights``, 0 where none); among points equally high, the one
  of the face latest in the mesh wins (the last in SMNet's point cloud, as its ``scatter_max`` keeps);
  ``mask`` = some point fell in the cell. Empty cells are found with :meth:`torch.Tensor.scatter_reduce`
  (``amax``), which needs no "argmax of an empty cell" convention (the trap of SMNet's issue #11).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from t4m.constants import CLASS_NAMES
from t4m.data.reference import read_floor_maps
from t4m.layout import FLOOR_INFO_FILE, FLOOR_SEMMAP_DIR, scene_file, write_floor_semmap, write_json
from t4m.layout.schema import MAP_HEIGHTS, MAP_SEMANTIC
from t4m.render.mesh import MeshFileError, SemanticMesh
from t4m.render.scenes import SceneLoader

__all__ = [
    "FLOOR_PADDING",
    "Downloaded",
    "FloorGT",
    "build_gt_maps",
    "compare_heights",
    "compare_maps",
    "floor_info",
    "gt_maps",
    "point_cells",
    "read_downloaded",
    "sample_faces",
]

FLOOR_PADDING = 2.0
"""Metres added to a scene's ``sizes`` (``houses_dim.json``) for its floor map."""


class FloorGT(NamedTuple):
    """Ground-truth maps of one floor, ``(H, W)`` each, and its ``y_min_value``.

    Attributes:
        semantic: int32 label of the highest point (0: none).
        instance: int32 object id of the highest point (-1: none).
        heights: float32 ``y - y_min + 1`` of the highest point, metres above ``y_min`` plus 1 (0 where none).
        mask: bool, some point fell in the cell.
        y_min: metres, lowest y of the labelled points inside the map (0.0 when none): SMNet's
            ``y_min_value``.
    """

    semantic: np.ndarray
    instance: np.ndarray
    heights: np.ndarray
    mask: np.ndarray
    y_min: float


def floor_info(center: Sequence[float], sizes: Sequence[float], resolution: float = 0.02) -> dict[str, list]:
    """Floor map geometry of a scene from its ``houses_dim.json`` ``center`` and ``sizes``.

    Returns:
        ``{"dim": [W, 0, H], "central_pos": [x, 0, z], "map_world_shift": [x, 0, z]}`` (cells, metres); the
        ``semmap_GT_info.json`` entry adds ``y_min_value`` from the points (:attr:`FloorGT.y_min`).
    """
    cx, _, cz = (float(v) for v in center)
    sx, _, sz = (float(v) + FLOOR_PADDING for v in sizes)
    return {
        "dim": [round(sx / resolution), 0, round(sz / resolution)],
        "central_pos": [cx, 0.0, cz],
        "map_world_shift": [cx - sx / 2.0, 0.0, cz - sz / 2.0],
    }


def sample_faces(
    vertices: np.ndarray, faces: np.ndarray, step: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """SMNet's points of triangles: the corners, and a grid every ``step`` metres along the two edges from
    corner 0.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` vertex indices.
        step: metres between samples along each edge.

    Returns:
        points ``(P, 3)`` float32 and the face of each point ``(P,)`` int64.
    """
    corners = vertices[faces].astype(np.float64)  # (F, 3, 3)
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    l1 = np.maximum(np.linalg.norm(e1, axis=1), 1e-12)
    l2 = np.maximum(np.linalg.norm(e2, axis=1), 1e-12)
    # rows i (s = i * step / |e1|) and, per row, the samples j with s + j * step / |e2| <= 1
    rows = np.floor(l1 / step + 1e-9).astype(np.int64) + 1
    row_face = np.repeat(np.arange(len(faces)), rows)
    s = (np.arange(int(rows.sum())) - np.repeat(np.cumsum(rows) - rows, rows)) * step / l1[row_face]
    count = np.floor(np.maximum(1.0 - s, 0.0) * l2[row_face] / step + 1e-9).astype(np.int64) + 1
    row = np.repeat(np.arange(len(s)), count)
    face = row_face[row]
    t = (np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)) * step / l2[face]
    grid = corners[face, 0] + s[row, None] * e1[face] + t[:, None] * e2[face]
    points = np.concatenate([corners.reshape(-1, 3), grid]).astype(np.float32)
    owners = np.concatenate([np.repeat(np.arange(len(faces)), 3), face])
    return points, owners


def _chunks(
    vertices: np.ndarray, faces: np.ndarray, chosen: np.ndarray, step: float, points: int
) -> list[np.ndarray]:
    """``chosen`` faces split into runs of about ``points`` samples each."""
    corners = vertices[faces[chosen]].astype(np.float64)
    n1 = np.floor(np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1) / step) + 1
    n2 = np.floor(np.linalg.norm(corners[:, 2] - corners[:, 0], axis=1) / step) + 1
    run = np.floor(np.cumsum(n1 * n2 / 2) / points).astype(np.int64)
    return [chosen[run == k] for k in np.unique(run)]


def point_cells(
    points: np.ndarray, world_shift: Sequence[float], map_size: Sequence[int], resolution: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Map cells of points by SMNet's arithmetic: ``points -= world_shift`` on float32 points (the shift is
    float64), then ``round(p / resolution)`` in float32, rounding half to even.

    Args:
        points: ``(P, 3)`` float32 world metres.
        world_shift: ``map_world_shift`` ``(x, y, z)`` metres.
        map_size: ``(H, W)`` cells.
        resolution: metres per cell.

    Returns:
        ``inside`` ``(P,)`` bool (the point's cell is on the map), ``cell`` ``(P_in,)`` int64 flat index
        ``row * W + col`` and ``y`` ``(P_in,)`` float32 shifted height, of the points inside.
    """
    height, width = int(map_size[0]), int(map_size[1])
    shifted = np.array(points, dtype=np.float32)
    shifted -= np.asarray(world_shift, dtype=np.float64)
    vertices = torch.from_numpy(shifted)
    col, row = (vertices[:, 0] / resolution).round(), (vertices[:, 2] / resolution).round()
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    cell = (row[inside] * width + col[inside]).long()
    return inside, cell, vertices[inside, 1]


def gt_maps(
    mesh: SemanticMesh,
    object_label: np.ndarray,
    world_shift: Sequence[float],
    map_size: Sequence[int],
    resolution: float = 0.02,
    step: float = 0.01,
    points_per_chunk: int = 1 << 22,
) -> FloorGT:
    """SMNet's ground-truth maps of a scene's semantic mesh (module docstring).

    Args:
        mesh: the scene's semantic mesh.
        object_label: ``(M,)`` t4m label of object id ``0 .. M - 1`` (its labels > 0 whitelist the level's
            labelled objects; :attr:`t4m.render.mesh.MeshScene.object_label`).
        world_shift: ``map_world_shift`` ``(x, y, z)`` metres of the floor map.
        map_size: ``(H, W)`` cells.
        resolution: metres per cell.
        step: metres between point samples along the triangle edges (1 cm in SMNet).
        points_per_chunk: about how many points are sampled at once (bounds memory).

    Returns:
        :class:`FloorGT`.
    """
    height, width = int(map_size[0]), int(map_size[1])
    labels = np.concatenate([np.asarray(object_label, np.int64), [0]])
    objects = np.where((mesh.face_object >= 0) & (mesh.face_object < len(labels) - 1), mesh.face_object, -1)
    face_label = labels[objects]
    chosen = np.flatnonzero(face_label > 0)
    cells = height * width
    # highest shifted y per cell; the heights y - y_min + 1 are a non-decreasing function of y, so the
    # highest point is the same before and after the offset and y_min can be known only at the end
    best = torch.full((cells,), float("-inf"), dtype=torch.float32)
    best_label = torch.zeros(cells, dtype=torch.long)
    best_object = torch.full((cells,), -1, dtype=torch.long)
    y_min = torch.tensor(float("inf"), dtype=torch.float32)
    for block in _chunks(mesh.vertices, mesh.faces, chosen, step, points_per_chunk):
        points, owner = sample_faces(mesh.vertices, mesh.faces[block], step)
        inside, cell, y = point_cells(points, world_shift, map_size, resolution)
        if len(y) == 0:
            continue
        face = torch.from_numpy(block[owner[inside.numpy()]])
        y_min = torch.minimum(y_min, y.min())
        chunk_best = torch.full((cells,), float("-inf"), dtype=torch.float32).scatter_reduce(
            0, cell, y, "amax"
        )
        top = y == chunk_best[cell]
        winner = torch.full((cells,), -1, dtype=torch.long).scatter_reduce(0, cell[top], face[top], "amax")
        better = (winner >= 0) & (chunk_best >= best)  # later chunks hold later faces: they win ties
        pick = winner[better]
        best[better] = chunk_best[better]
        best_label[better] = torch.from_numpy(face_label)[pick]
        best_object[better] = torch.from_numpy(objects)[pick]
    mask = torch.isfinite(best)
    y_min = y_min if bool(mask.any()) else torch.tensor(0.0)
    heights = torch.where(mask, (best - y_min) + 1.0, 0.0)  # float32, in SMNet's order
    shape = (height, width)
    return FloorGT(
        semantic=best_label.view(shape).numpy().astype(np.int32),
        instance=best_object.view(shape).numpy().astype(np.int32),
        heights=heights.view(shape).numpy(),
        mask=mask.view(shape).numpy(),
        y_min=float(y_min),
    )


def compare_maps(ours: np.ndarray, theirs: np.ndarray, num_classes: int = 13) -> dict[str, object]:
    """How two ``(H, W)`` label maps differ: cells that differ, and per class the cells each map gives it.

    Returns:
        ``{"cells": H * W, "differ": n, "share": n / cells, "classes": {label: {"ours": a, "theirs": b,
        "both": c}}}`` (labels present in either map).
    """
    if ours.shape != theirs.shape:
        raise ValueError(f"maps of different sizes: {ours.shape} and {theirs.shape}")
    differ = int((ours != theirs).sum())
    classes: dict[int, Mapping[str, int]] = {}
    for label in range(num_classes):
        a, b = ours == label, theirs == label
        if a.any() or b.any():
            classes[label] = {"ours": int(a.sum()), "theirs": int(b.sum()), "both": int((a & b).sum())}
    return {
        "cells": int(ours.size),
        "differ": differ,
        "share": differ / max(1, ours.size),
        "classes": classes,
    }


def compare_heights(ours: np.ndarray, theirs: np.ndarray, atol: float = 1e-6) -> dict[str, float | int]:
    """How two ``(H, W)`` ``map_heights`` differ: cells more than ``atol`` metres apart and the largest gap.

    Returns:
        ``{"cells": H * W, "differ": n, "max_abs": metres}``.
    """
    if ours.shape != theirs.shape:
        raise ValueError(f"height maps of different sizes: {ours.shape} and {theirs.shape}")
    gap = np.abs(ours.astype(np.float64) - theirs.astype(np.float64))
    return {"cells": int(gap.size), "differ": int((gap > atol).sum()), "max_abs": float(gap.max(initial=0.0))}


class Downloaded(NamedTuple):
    """A downloaded floor's ground truth: ``map_semantic`` ``(H, W)`` int64, ``map_heights`` ``(H, W)``
    float32 (None when the file has none) and ``y_min_value`` (None when no ``semmap_GT_info.json`` has the
    scene)."""

    semantic: np.ndarray
    heights: np.ndarray | None
    y_min: float | None


def read_downloaded(folder: Path, env: str) -> Downloaded:
    """A downloaded floor: ``{folder}/semmap/{env}.h5`` or ``{folder}/{env}.h5``, and ``y_min_value`` of
    ``{folder}/semmap_GT_info.json`` (else of the copy shipped with t4m)."""
    for path in (scene_file(folder, FLOOR_SEMMAP_DIR, env), folder / f"{env}.h5"):
        if path.is_file():
            try:
                with h5py.File(path, "r") as f:
                    semantic = np.asarray(f[MAP_SEMANTIC.key], dtype=np.int64)
                    stored = f.get(MAP_HEIGHTS.key)
                    heights = None if stored is None else np.asarray(stored, dtype=np.float32)
            except (OSError, KeyError) as err:
                raise ValueError(f"cannot read '{MAP_SEMANTIC.key}' of {path}: {err}") from err
            floors = read_floor_maps(folder)
            return Downloaded(semantic, heights, floors[env].y_min if env in floors else None)
    raise FileNotFoundError(f"no downloaded ground truth for {env} in {folder} (semmap/{env}.h5 or {env}.h5)")


def _comparison_table(env: str, report: Mapping[str, object]) -> Table:
    table = Table(
        title=f"{env}: {report['differ']} of {report['cells']} cells differ ({report['share']:.2%})"
    )
    for column in ("label", "ours", "downloaded", "both"):
        table.add_column(column, justify="left" if column == "label" else "right")
    for label, counts in report["classes"].items():
        table.add_row(CLASS_NAMES[label], str(counts["ours"]), str(counts["theirs"]), str(counts["both"]))
    return table


def _print_comparison(console: Console, env: str, gt: FloorGT, theirs: Downloaded) -> None:
    """Print how a floor's maps and ``y_min_value`` differ from the downloaded ones."""
    console.print(_comparison_table(env, compare_maps(gt.semantic.astype(np.int64), theirs.semantic)))
    if theirs.heights is None:
        console.print(f"{env}: map_heights: the downloaded file has none")
    else:
        heights = compare_heights(gt.heights, theirs.heights)
        console.print(
            f"{env}: map_heights: {heights['differ']} of {heights['cells']} cells differ by more than 1e-6 m "
            f"(largest {heights['max_abs']:.6f} m)"
        )
    if theirs.y_min is None:
        console.print(f"{env}: y_min_value: ours {gt.y_min:.6f}, no downloaded semmap_GT_info.json entry")
    else:
        console.print(
            f"{env}: y_min_value: ours {gt.y_min:.6f}, downloaded {theirs.y_min:.6f} "
            f"(difference {gt.y_min - theirs.y_min:+.6f} m)"
        )


def build_gt_maps(
    source: str | Path,
    out: str | Path,
    houses_dim: str | Path,
    scenes: Sequence[str] | None = None,
    replica: bool = False,
    resolution: float = 0.02,
    compare: str | Path | None = None,
    console: Console | None = None,
) -> dict[str, str]:
    """``t4m-data gt-maps``: ground-truth floor maps of scenes, optionally diffed against downloaded ones.

    Writes ``{out}/semmap/{env}.h5`` (``map_semantic``, ``map_instance``, ``map_heights``, ``mask``) and
    ``{out}/semmap_GT_info.json`` (:func:`floor_info` of ``houses_dim.json`` and the points' ``y_min_value``;
    entries already there for other scenes are kept). With ``compare``, prints per scene the cells that
    differ and each class's cell counts, the ``map_heights`` cells that differ and the two ``y_min_value``.

    Returns:
        ``{env: error}`` of the scenes that failed (the others are written).
    """
    out, dims_path = Path(out), Path(houses_dim)
    if not dims_path.is_file():
        raise FileNotFoundError(f"houses_dim.json not found: {dims_path}")
    dims = json.loads(dims_path.read_text())
    envs = list(scenes) if scenes is not None else sorted(dims)
    console = console or Console()
    load = SceneLoader(source, "replica" if replica else "mp3d")
    info_path = out / FLOOR_INFO_FILE
    floors = json.loads(info_path.read_text()) if info_path.is_file() else {}
    failed: dict[str, str] = {}
    for env in envs:
        try:
            if env not in dims:
                raise ValueError(f"scene {env} is not in {dims_path}")
            info = floor_info(dims[env]["center"], dims[env]["sizes"], resolution)
            width, _, height = info["dim"]
            scene = load(env)
            gt = gt_maps(
                scene.semantic, scene.object_label, info["map_world_shift"], (height, width), resolution
            )
            write_floor_semmap(
                out,
                env,
                torch.from_numpy(gt.semantic),
                map_instance=gt.instance,
                map_heights=gt.heights,
                mask=gt.mask,
            )
            floors[env] = {**info, "y_min_value": gt.y_min}
            console.print(f"{env}: {height} x {width} cells, {int(gt.mask.sum())} with an object")
            if compare is not None:
                _print_comparison(console, env, gt, read_downloaded(Path(compare), env))
        except (MeshFileError, FileNotFoundError, ValueError, KeyError) as err:
            failed[env] = str(err)
    write_json(info_path, floors)
    return failed
