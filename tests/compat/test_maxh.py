"""Published maxH indices (into inlier pixels) <-> t4m's flat pixel indices."""

from __future__ import annotations

import pytest
import torch

from t4m.compat import pixels_to_published_indices, published_indices_to_pixels
from t4m.geometry import habitat_to_camera_to_world, project_to_map, smnet_intrinsics


def random_case(shape=(2, 3), size=(6, 8), cells=30, seed=0):
    gen = torch.Generator().manual_seed(seed)
    masks = torch.rand(*shape, *size, generator=gen) < 0.3
    counts = (~masks).flatten(-2).sum(-1, keepdim=True)
    published = (torch.rand(*shape, cells, generator=gen) * counts).long().int()
    published[torch.rand(*shape, cells, generator=gen) < 0.3] = -1
    return published, masks


def test_matches_a_per_frame_reference() -> None:
    published, masks = random_case()
    pixels = published_indices_to_pixels(published, masks)
    assert pixels.dtype == torch.long and pixels.shape == published.shape
    for b in range(2):
        for t in range(3):
            inliers = torch.nonzero(~masks[b, t].flatten()).squeeze(1)
            idx = published[b, t].long()
            want = torch.where(idx >= 0, inliers[idx.clamp_min(0)], -1)
            assert torch.equal(pixels[b, t], want)
    assert torch.equal(pixels_to_published_indices(pixels, masks), published.long())


def test_unbatched_round_trip() -> None:
    published, masks = random_case(shape=(4,), seed=1)
    pixels = published_indices_to_pixels(published, masks)
    assert torch.equal(pixels_to_published_indices(pixels, masks), published.long())
    assert torch.equal(pixels < 0, published < 0)


def test_projection_winners_round_trip() -> None:
    """t4m's own projection gives inlier winners; their published form converts back exactly."""
    height, width = 24, 32
    positions = torch.tensor([0.0, 1.25, 0.0]).expand(1, 2, 3)
    yaw = torch.tensor([[0.0, 0.3]])
    rotations = torch.stack(
        (torch.zeros_like(yaw), torch.sin(yaw / 2), torch.zeros_like(yaw), torch.cos(yaw / 2)), -1
    )
    depth = 1.0 + torch.rand(1, 2, height, width, generator=torch.Generator().manual_seed(0))
    depth[..., :3, :] = 0.0
    projection = project_to_map(
        depth,
        smnet_intrinsics(height, width),
        habitat_to_camera_to_world(positions, rotations),
        torch.tensor([[-0.5, 0.0, -2.0]]),
        map_size=(20, 20),
        resolution=0.05,
    )
    masks = ~projection.inlier
    published = pixels_to_published_indices(projection.indices, masks)
    assert bool((published >= 0).any())
    assert torch.equal(published_indices_to_pixels(published.int(), masks), projection.indices)


def test_errors() -> None:
    published, masks = random_case()
    with pytest.raises(ValueError, match="beyond the number of inlier pixels"):
        published_indices_to_pixels(published + 48, masks)
    with pytest.raises(ValueError, match="disagree"):
        published_indices_to_pixels(published[:, :2], masks)
    with pytest.raises(ValueError, match="leading dims"):
        published_indices_to_pixels(published, masks[0])
    with pytest.raises(TypeError, match="bool"):
        published_indices_to_pixels(published, masks.int())
    with pytest.raises(TypeError, match="integer"):
        published_indices_to_pixels(published.float(), masks)
    pixels = published_indices_to_pixels(published, masks)
    outlier = torch.nonzero(masks[0, 0].flatten())[0]
    pixels[0, 0, 0] = outlier
    with pytest.raises(ValueError, match="outlier pixel"):
        pixels_to_published_indices(pixels, masks)
    with pytest.raises(ValueError, match="beyond the frame"):
        pixels_to_published_indices(pixels + 48, masks)
