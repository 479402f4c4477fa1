"""The layout's crop rules: SMNet's maxH indices and crop placement."""

from __future__ import annotations

import pytest
import torch

from t4m.compat.maxh import pixels_to_published_indices
from t4m.geometry import depth_to_world_points, project_to_map, smnet_intrinsics
from t4m.layout import place_crop, published_maxh


def test_published_maxh_rules() -> None:
    # one frame of 1 x 5 pixels on a 1 x 2 map of 1 m cells; the camera is at height 1.0
    points = torch.tensor(
        [[[[0.1, 0.5, 0.0], [0.2, 0.9, 0.0], [0.9, 0.3, 0.1], [1.0, 2.0, 0.0], [5.0, 0.0, 0.0]]]]
    )
    depth = torch.tensor([[[1.0, 1.0, 0.0, 1.0, 1.0]]])  # pixel 2 has no depth
    indices, outliers = published_maxh(
        points, depth, torch.tensor([1.0]), torch.zeros(3), (1, 2), resolution=1.0, ceiling_margin=0.5
    )
    # pixel 3 is above the ceiling clip (2.0 > 1.5), pixel 4 outside the map, pixel 2 without depth
    assert outliers.tolist() == [[[False, False, True, True, True]]]
    # cell 0 holds pixels 0 and 1: the higher (1, rank 1) wins; cell 1 (x in [0.5, 1.5)) holds nothing
    assert indices.tolist() == [[1, -1]]


def test_published_maxh_agrees_with_project_to_map() -> None:
    generator = torch.Generator().manual_seed(0)
    depth = 0.5 + 4.0 * torch.rand(3, 12, 16, generator=generator)
    depth[:, :2] = 0.0
    pose = torch.eye(4).expand(3, 4, 4).clone()
    pose[:, :3, :3] = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))  # a level camera looking along +z
    pose[:, 1, 3] = 1.25
    intrinsics = smnet_intrinsics(12, 16)
    shift = torch.tensor([-2.0, 0.0, 0.0])
    online = project_to_map(depth[None], intrinsics, pose[None], shift[None], (30, 40), 0.1)
    points = depth_to_world_points(depth[None], intrinsics, pose[None])[0]
    ranks, outliers = published_maxh(points, depth, pose[:, 1, 3], shift, (30, 40), 0.1)
    assert torch.equal(outliers, ~online.inlier[0])
    assert torch.equal(ranks, pixels_to_published_indices(online.indices[0], outliers))


def test_place_crop_centres_on_the_observed_cells_and_clips() -> None:
    observed = torch.zeros(50, 60, dtype=torch.bool)
    observed[20:31, 30:41] = True  # centroid (25, 35)
    assert place_crop(observed, (10, 10)) == (20, 29, 30, 39)
    observed[:] = False
    observed[45:, 55:] = True
    assert place_crop(observed, (20, 20)) == (30, 49, 40, 59)
    with pytest.raises(ValueError, match="does not fit"):
        place_crop(observed, (60, 10))
