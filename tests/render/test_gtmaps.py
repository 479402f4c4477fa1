"""Ground-truth maps from the semantic mesh (SMNet's point sampling): against the world's analytic maps, and
cell by cell and value by value against SMNet's rasteriser written out below."""

from __future__ import annotations

import io
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from rich.console import Console

from t4m.geometry import project_to_map
from t4m.render import load_house
from t4m.render.gtmaps import build_gt_maps, compare_maps, floor_info, gt_maps, sample_faces
from t4m.render.mesh import SemanticMesh
from t4m.world import render, topdown_labels
from tests.render.conftest import HEIGHT, INTRINSICS, WIDTH

RES = 0.02


def smnet_rasterise(
    points: np.ndarray, sem: np.ndarray, obj: np.ndarray, shift: list[float], width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """SMNet's ``build_semmap_from_obj_point_cloud.py`` on an object point cloud, in its order and precision:
    float32 vertices, ``vertices -= map_world_shift``, float32 ``round(v / res)``, points off the map dropped,
    ``y_min`` over the points left, heights ``y - y_min + 1`` maximised per cell from zeros.

    Returns:
        semantic, instance (-1 none), heights, mask, each ``(H, W)``, and ``y_min_value``.
    """
    vertices = np.array(points, dtype=np.float32)
    vertices -= np.asarray(shift)
    vertices = torch.FloatTensor(vertices)
    x, z = (vertices[:, 0] / RES).round(), (vertices[:, 2] / RES).round()
    off = (x >= width) | (z >= height) | (x < 0) | (z < 0)
    y, x, z, sem, obj = vertices[~off, 1], x[~off], z[~off], sem[~off.numpy()], obj[~off.numpy()]
    cells = width * height
    semantic, instance = np.zeros(cells, np.int64), np.full(cells, -1, np.int64)
    if len(y) == 0:
        flat = np.zeros(cells, np.float32)
        return (
            semantic.reshape(height, width),
            instance.reshape(height, width),
            flat.reshape(height, width),
            (flat.reshape(height, width) > 0),
            0.0,
        )
    min_y = y.min()
    y = y - min_y
    y += 1.0
    index = (width * z + x).long()
    heights = torch.zeros(cells).scatter_reduce(0, index, y, "amax")
    # by cell, then height, then position: each cell's highest point last, the last of equally high ones
    # (SMNet's scatter_max keeps the last index of a tie)
    order = np.lexsort((y.numpy(), index.numpy()))
    last = order[np.r_[np.diff(index.numpy()[order]) != 0, True]]
    semantic[index.numpy()[last]], instance[index.numpy()[last]] = sem[last], obj[last]
    mask = np.zeros(cells, bool)
    mask[index.numpy()] = True
    shape = (height, width)
    return (
        semantic.reshape(shape),
        instance.reshape(shape),
        heights.numpy().reshape(shape),
        mask.reshape(shape),
        float(min_y),
    )


def _reference(mesh: SemanticMesh, labels: np.ndarray, shift: list[float], size: tuple[int, int]) -> tuple:
    """SMNet's rasteriser on the object point cloud of the mesh's labelled faces, in SMNet's order (face by
    face: its corners, then its grid; t4m's point sampling)."""
    face_label = np.array([labels[o] if 0 <= o < len(labels) else 0 for o in mesh.face_object], np.int64)
    chosen = np.flatnonzero(face_label > 0)
    points, owner = sample_faces(mesh.vertices, mesh.faces[chosen])
    order = np.argsort(owner, kind="stable")
    points, owner = points[order], owner[order]
    return smnet_rasterise(
        points, face_label[chosen][owner], mesh.face_object[chosen][owner], shift, size[1], size[0]
    )


def _assert_as_smnet(
    mesh: SemanticMesh, labels: np.ndarray, shift: list[float], size: tuple[int, int], chunk: int = 1 << 22
):
    gt = gt_maps(mesh, labels, shift, size, points_per_chunk=chunk)
    semantic, instance, heights, mask, y_min = _reference(mesh, labels, shift, size)
    np.testing.assert_array_equal(gt.semantic, semantic)
    np.testing.assert_array_equal(gt.instance, instance)
    np.testing.assert_array_equal(gt.mask, mask)
    assert gt.heights.dtype == np.float32 and np.array_equal(gt.heights, heights)  # bit for bit
    assert gt.y_min == y_min
    return gt


def _boxes(
    boxes: list[tuple[list[float], list[float]]], triangles: list[list[list[float]]] = ()
) -> SemanticMesh:
    """A semantic mesh of boxes ``(lo, hi)`` (12 triangles each) and loose triangles; object id = position
    in the list (boxes first)."""
    vertices, faces, objects = [], [], []
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    for k, (lo, hi) in enumerate(boxes):
        base = len(vertices)
        vertices += [
            [(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[m][2]] for i in (0, 1) for j in (0, 1) for m in (0, 1)
        ]
        for a, b, c, d in quads:
            faces += [[base + a, base + b, base + c], [base + a, base + c, base + d]]
            objects += [k, k]
    for k, triangle in enumerate(triangles, start=len(boxes)):
        faces.append([len(vertices), len(vertices) + 1, len(vertices) + 2])
        vertices += triangle
        objects.append(k)
    return SemanticMesh(
        np.asarray(vertices, np.float32), np.asarray(faces, np.int32), np.asarray(objects, np.int64)
    )


SHIFT = [-3.52, 0.0, 1.37]
SIZE = (40, 50)  # x in [-3.52, -2.52), z in [1.37, 2.17)
RAISED = _boxes(
    [
        ([-3.30, 3.1, 1.50], [-2.79, 3.5, 1.85]),  # a block on a floor at 3.1 m; x = -2.79: a half-cell edge
        ([-3.0, 3.8, 1.61], [-2.69, 3.84, 2.01]),  # a table top above it, overlapping in plan: it wins
        ([-5.0, 2.0, 1.5], [-4.5, 2.5, 1.7]),  # labelled but off the map: not in y_min
        ([-3.4, 1.0, 1.5], [-3.2, 1.2, 1.7]),  # below, on the map, but void
        ([-2.9, 3.3, 1.41], [-2.6, 3.5, 1.7]),  # top level with the block's, overlapping it: ties
    ],
    [[[-3.9, 2.5, 1.6], [-3.3, 3.05, 1.6], [-3.3, 3.05, 1.8]]],  # a ramp from off the map onto it
)
RAISED_LABELS = np.array([3, 5, 2, 0, 4, 7])


def test_floor_info_follows_houses_dim() -> None:
    info = floor_info([6.0, 1.5, 3.0], [19.875, 3.0, 9.38], 0.02)
    assert info["dim"] == [1094, 0, 569] and info["central_pos"] == [6.0, 0.0, 3.0]
    np.testing.assert_allclose(info["map_world_shift"], [6.0 - 21.875 / 2, 0.0, 3.0 - 11.38 / 2])
    assert "y_min_value" not in info  # it comes from the points


@pytest.mark.parametrize("chunk", [1 << 22, 3000])
def test_a_raised_floor_with_overlaps_and_half_cell_edges_is_smnets(chunk: int) -> None:
    gt = _assert_as_smnet(RAISED, RAISED_LABELS, SHIFT, SIZE, chunk)
    assert (
        2.5 < gt.y_min < 3.05
    )  # the ramp's lowest point on the map, not the box bottom, the void or off-map
    top = gt.instance == 1
    assert top.any() and np.allclose(gt.heights[top], 3.84 - gt.y_min + 1.0)  # the higher object wins
    assert (gt.semantic[top] == 5).all() and ((gt.instance == 0) & gt.mask).any()
    tie = (gt.heights == gt.heights[gt.instance == 4].max()) & gt.mask  # the level tops of objects 0 and 4
    assert (gt.instance[tie] == 4).any() and (gt.instance[tie] == 0).any()
    assert (gt.heights[~gt.mask] == 0).all() and (gt.heights[gt.mask] >= 1.0).all()
    points, _ = sample_faces(RAISED.vertices, RAISED.faces[RAISED.face_object == 0])
    wide = np.round((points[:, 0].astype(np.float64) - SHIFT[0]) / RES)  # float64 arithmetic ...
    narrow = np.array(points, np.float32)
    narrow -= np.asarray(SHIFT)
    assert (wide != (torch.from_numpy(narrow[:, 0]) / RES).round().numpy()).any()  # ... puts some elsewhere


def test_a_floor_without_labelled_objects() -> None:
    gt = _assert_as_smnet(RAISED, np.zeros(6, np.int64), SHIFT, SIZE)
    assert gt.y_min == 0.0 and not gt.mask.any() and not gt.heights.any() and (gt.instance == -1).all()
    off_map = gt_maps(RAISED, np.array([0, 0, 2, 0, 0, 0]), SHIFT, SIZE)  # labelled points, none on the map
    assert off_map.y_min == 0.0 and not off_map.mask.any()


def test_an_exported_house_upper_level_is_smnets(mp3d_export) -> None:
    root, exported = mp3d_export
    house = load_house(root, "synth0000")
    dims = json.loads((root / "houses_dim.json").read_text())
    env = exported[1].env
    info = floor_info(**dims[env])
    width, _, height = info["dim"]
    scene = house.scene(1)
    gt = _assert_as_smnet(scene.semantic, scene.object_label, info["map_world_shift"], (height, width))
    assert gt.mask.any() and gt.y_min > 1.0  # the level above 0


def test_gt_maps_command_writes_and_compares_heights_and_y_min(mp3d_export, tmp_path: Path) -> None:
    root, exported = mp3d_export
    env = exported[1].env
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    console = Console(file=io.StringIO(), width=200)
    assert build_gt_maps(root, ours, root / "houses_dim.json", [env], console=console) == {}
    info = json.loads((ours / "semmap_GT_info.json").read_text())[env]
    with h5py.File(ours / "semmap" / f"{env}.h5", "r") as f:
        heights, semantic, mask = f["map_heights"][()], f["map_semantic"][()], f["mask"][()]
    assert (heights[mask] >= 1.0).all() and (heights[~mask] == 0).all() and info["y_min_value"] > 1.0
    (theirs / "semmap").mkdir(parents=True)
    changed = heights.copy()
    changed[np.argwhere(mask)[0][0], np.argwhere(mask)[0][1]] += 0.25
    with h5py.File(theirs / "semmap" / f"{env}.h5", "w") as f:
        f["map_semantic"], f["map_heights"] = semantic, changed
    shifted = {env: {**info, "y_min_value": info["y_min_value"] - 0.5}}
    (theirs / "semmap_GT_info.json").write_text(json.dumps(shifted))
    console = Console(file=io.StringIO(), width=200)
    build_gt_maps(root, tmp_path / "again", root / "houses_dim.json", [env], compare=theirs, console=console)
    printed = console.file.getvalue()
    assert f"0 of {semantic.size} cells differ" in printed
    assert f"map_heights: 1 of {semantic.size} cells differ" in printed and "largest 0.250000 m" in printed
    assert "(difference +0.500000 m)" in printed


def test_point_samples_cover_the_triangle_every_step() -> None:
    vertices = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.05]])
    points, face = sample_faces(vertices, np.array([[0, 1, 2]]), step=0.01)
    assert (face == 0).all()
    grid = points[3:]
    assert len(grid) == sum(1 for i in range(11) for j in range(6) if i / 10 + j / 5 <= 1 + 1e-9)
    np.testing.assert_allclose(points[:3], vertices)
    assert np.allclose(grid[:, 1], 0) and grid[:, 0].max() <= 0.1 + 1e-6


def test_gt_maps_agree_with_the_analytic_top_down_maps(mp3d_export) -> None:
    root, exported = mp3d_export
    house = load_house(root, "synth0000")
    dims = json.loads((root / "houses_dim.json").read_text())
    for level, scene in enumerate(exported):
        info = floor_info(**dims[scene.env])
        width, _, height = info["dim"]
        shift = info["map_world_shift"]
        scene_mesh = house.scene(level)
        gt = gt_maps(scene_mesh.semantic, scene_mesh.object_label, shift, (height, width))
        size, shift64 = (height, width), torch.tensor(shift, dtype=torch.float64)
        expected = topdown_labels(scene.scene, shift64, size, 0.02)
        frames = render(scene.scene, scene.tour, INTRINSICS, HEIGHT, WIDTH)
        observed = project_to_map(
            frames.depth[None], INTRINSICS, scene.tour[None], shift64[None].float(), size, 0.02
        ).observed[0]
        agree = torch.from_numpy(gt.semantic).long() == expected
        assert observed.any() and agree[observed].float().mean() >= 0.99
        assert (gt.semantic > 0).any() and np.array_equal(gt.mask, gt.instance >= 0)
        labelled = gt.instance >= 0  # every labelled cell's object is a box of that label
        labels = house.level_labels(level)[gt.instance[labelled]]
        assert np.array_equal(labels, gt.semantic[labelled])
        report = compare_maps(gt.semantic, expected.numpy().astype(np.int32))
        assert report["differ"] == int((~agree).sum()) and report["cells"] == height * width
