"""Ground-truth maps from the semantic mesh (SMNet's point sampling) against the world's analytic maps."""

from __future__ import annotations

import json

import numpy as np
import torch

from t4m.geometry import project_to_map
from t4m.render import load_house
from t4m.render.gtmaps import compare_maps, floor_info, gt_maps, sample_faces
from t4m.world import render, topdown_labels
from tests.render.conftest import HEIGHT, INTRINSICS, WIDTH


def test_floor_info_follows_houses_dim() -> None:
    info = floor_info([6.0, 1.5, 3.0], [19.875, 3.0, 9.38], 0.02)
    assert info["dim"] == [1094, 0, 569] and info["central_pos"] == [6.0, 0.0, 3.0]
    np.testing.assert_allclose(info["map_world_shift"], [6.0 - 21.875 / 2, 0.0, 3.0 - 11.38 / 2])
    assert info["y_min_value"] == 0.0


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
        gt = gt_maps(house.scene(level), shift, (height, width))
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
