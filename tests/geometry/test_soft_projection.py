"""Soft projection: its hard limit equals the max-height winners, gradients, layout and argument errors."""

from __future__ import annotations

import math

import pytest
import torch
from kornia.geometry.liegroup import Se3

from t4m.geometry import (
    SOFT_THRESHOLD,
    SoftProjector,
    SoftRule,
    cells_to_dense,
    habitat_to_camera_to_world,
    intrinsics_from_fov,
    project_to_map,
    soft_cells,
    soft_project_to_map,
    soft_splat,
    splat_features,
)

MAP = (40, 48)
RES = 0.05
RULE = SoftRule(RES)


def _scene(
    batch: int = 2, frames: int = 3, size: tuple[int, int] = (24, 32), seed: int = 0, dtype=torch.float32
):
    """Random depth (10 % missing), random poses around (1, 1, 1) m looking anywhere, 60-degree camera."""
    gen = torch.Generator().manual_seed(seed)
    height, width = size
    depth = torch.rand(batch, frames, height, width, generator=gen, dtype=dtype) * 1.5 + 0.3
    depth[torch.rand(batch, frames, height, width, generator=gen) < 0.1] = 0
    positions = torch.randn(batch, frames, 3, generator=gen, dtype=dtype) * 0.1 + 1.0
    pose = habitat_to_camera_to_world(positions, torch.randn(batch, frames, 4, generator=gen, dtype=dtype))
    intrinsics = intrinsics_from_fov(height, width, math.radians(60), dtype=dtype)
    return depth, intrinsics, pose, torch.zeros(batch, 3, dtype=dtype)


def _winner_features(features: torch.Tensor, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Features ``(K, C)`` of ``project_to_map``'s winners and rows ``b * N + cell``, sorted by t, b, cell."""
    batch, frames, channels = features.shape[:3]
    t, b, cell = torch.nonzero(indices.transpose(0, 1) >= 0, as_tuple=True)
    table = features.permute(0, 1, 3, 4, 2).reshape(batch, frames, -1, channels)
    return table[b, t, indices[b, t, cell]], b * indices.shape[2] + cell


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("tau", [0.0, 1e-6])
def test_hard_limit_with_nearest_weights_is_max_height(seed: int, tau: float) -> None:
    depth, intrinsics, pose, shift = _scene(seed=seed, dtype=torch.float64)
    features = torch.randn(*depth.shape[:2], 5, *depth.shape[2:], dtype=torch.float64)
    maxh = project_to_map(depth, intrinsics, pose, shift, MAP, RES)
    soft = soft_project_to_map(
        features, depth, intrinsics, pose, shift, MAP, SoftRule(RES, tau=tau, weights="nearest")
    )
    expected, cells = _winner_features(features, maxh.indices)
    assert torch.equal(soft.observed, maxh.observed)
    assert torch.equal(soft.cells, cells)
    assert (
        soft.counts
        == torch.bincount(torch.nonzero(maxh.indices.transpose(0, 1) >= 0)[:, 0], minlength=3).tolist()
    )
    torch.testing.assert_close(soft.values, expected, rtol=0, atol=1e-12)
    assert soft.mass.amax() == 1  # nearest weights: every reached cell has mass 1


def test_hard_z_buffer_breaks_ties_like_max_height() -> None:
    """Two pixels at the same height in one cell: tau = 0 takes the higher pixel index, as project_to_map."""
    depth = torch.full((1, 1, 1, 2), 2.0)
    intrinsics = torch.tensor([[1000.0, 0, 1.0], [0, 1000.0, 0.5], [0, 0, 1]])  # both rays nearly the axis
    pose = torch.eye(4)[None, None]
    shift = torch.tensor([[-0.5, 0.0, 1.5]])
    features = torch.tensor([1.0, 2.0]).reshape(1, 1, 1, 1, 2)
    maxh = project_to_map(depth, intrinsics, pose, shift, (20, 20), 0.1)
    soft = soft_project_to_map(
        features, depth, intrinsics, pose, shift, (20, 20), SoftRule(0.1, tau=0.0, weights="nearest")
    )
    assert int((maxh.indices >= 0).sum()) == 1 and int(maxh.indices.amax()) == 1
    assert soft.values.tolist() == [[2.0]]
    tied = soft_project_to_map(
        features, depth, intrinsics, pose, shift, (20, 20), SoftRule(0.1, tau=1e-6, weights="nearest")
    )
    assert tied.values.tolist() == [[1.5]]  # tau -> 0 shares the weight of exactly tied pixels


def test_weights_normalised_and_bounded() -> None:
    depth, intrinsics, pose, shift = _scene(seed=3)
    splat = soft_splat(depth[:, 0], intrinsics, pose[:, 0], shift, MAP, SoftRule(RES, tau=0.01))
    ones = splat_features(torch.ones(2, 1, 24, 32), splat)
    torch.testing.assert_close(ones, torch.ones_like(ones))  # a normalised weighted sum
    assert bool((splat.mass[splat.observed] > SOFT_THRESHOLD).all()) and bool((splat.mass <= 1 + 1e-6).all())
    assert bool((splat.mass[~splat.observed] <= SOFT_THRESHOLD).all())


@pytest.mark.parametrize("pixels", ["features", "image"])
def test_dense_cells_are_the_splat_s_cell_features(pixels: str) -> None:
    """soft_cells (index_add over the whole map, for fixed-size graphs) equals splat_features of soft_splat
    on its observed cells, and is 0 elsewhere."""
    depth, intrinsics, pose, shift = _scene(seed=4, dtype=torch.float64)
    rule = SoftRule(RES, tau=0.05, pixels=pixels)
    features = torch.randn(2, 6, 12, 16, dtype=torch.float64)
    cells, observed = soft_cells(features, depth[:, 0], intrinsics, pose[:, 0], shift, MAP, rule)
    splat = soft_splat(depth[:, 0], intrinsics, pose[:, 0], shift, MAP, rule, rule.grid((12, 16)))
    assert cells.shape == (2, MAP[0] * MAP[1], 6) and torch.equal(observed, splat.observed.flatten(1))
    expected = splat_features(features, splat)
    torch.testing.assert_close(cells.flatten(0, 1)[splat.rows], expected, rtol=0, atol=1e-12)
    assert not cells[~observed].any()


def test_bilinear_masses_of_one_point() -> None:
    """One point at the continuous cell coordinate (x, z) = (2.3, 4.6) reaches 4 cells bilinearly."""
    intrinsics = torch.tensor(
        [[100.0, 0, 0.5], [0, 100.0, 0.5], [0, 0, 1]], dtype=torch.float64
    )  # ray = axis
    pose = torch.eye(4, dtype=torch.float64)[None]
    pose[0, :3, 3] = torch.tensor([0.23, 1.0, 0.26], dtype=torch.float64)
    depth = torch.full((1, 1, 1), 0.2, dtype=torch.float64)
    splat = soft_splat(
        depth, intrinsics, pose, torch.zeros(1, 3, dtype=torch.float64), (8, 8), SoftRule(0.1, threshold=0.0)
    )
    expected = {(4, 2): 0.28, (4, 3): 0.12, (5, 2): 0.42, (5, 3): 0.18}
    assert [divmod(int(r), 8) for r in splat.rows] == list(expected)
    torch.testing.assert_close(
        splat.mass[0][splat.observed[0]], torch.tensor(list(expected.values()), dtype=torch.float64)
    )


def test_soft_z_buffer_is_a_softmax_of_heights() -> None:
    """Two pixels of one cell 2 cm apart in height: with tau = 1 cm the higher weighs 1 / (1 + e^-2)."""
    intrinsics = torch.tensor([[1e4, 0, 1.0], [0, 1e4, 0.5], [0, 0, 1]], dtype=torch.float64)
    pose = torch.tensor(
        [[1.0, 0, 0, 0.52], [0, 0, -1, 2.0], [0, 1, 0, 0.52], [0, 0, 0, 1]], dtype=torch.float64
    )
    depth = torch.tensor([[[1.0, 1.02]]], dtype=torch.float64)  # camera looking down: depth 1.0 is higher
    features = torch.eye(2, dtype=torch.float64).reshape(1, 2, 1, 2)
    splat = soft_splat(
        depth,
        intrinsics,
        pose[None],
        torch.zeros(1, 3, dtype=torch.float64),
        (20, 20),
        SoftRule(0.1, tau=0.01, weights="nearest"),
    )
    high = 1 / (1 + math.exp(-2))
    torch.testing.assert_close(
        splat_features(features, splat), torch.tensor([[high, 1 - high]], dtype=torch.float64)
    )
    assert float(splat.mass.sum()) == pytest.approx(1.0)


def test_projector_module_and_dense_map() -> None:
    depth, intrinsics, pose, shift = _scene()
    features = torch.randn(2, 3, 4, 6, 8)
    projector = SoftProjector(MAP, RES)
    out = projector(features, depth, intrinsics, pose, shift)
    assert out.values.shape == (sum(out.counts), 4) and out.mass.shape == (2, 3, *MAP)
    assert out.observed.shape == (2, *MAP) and "tau=0.01" in repr(projector)
    first = projector.splat(depth[:, 0], intrinsics, pose[:, 0], shift, (6, 8))
    step = splat_features(features[:, 0], first)
    torch.testing.assert_close(step, out.values[: out.counts[0]])  # one step alone = the step's entries
    dense = cells_to_dense(step, first.rows, 2, MAP)
    assert dense.shape == (2, 4, *MAP)
    assert torch.equal(dense.abs().sum(1) > 0, first.observed & (dense.abs().sum(1) > 0))
    image = SoftProjector(MAP, RES, pixels="image")(features, depth, intrinsics, pose, shift)
    assert image.observed.sum() >= out.observed.sum()  # every pixel reaches at least the grid's cells


def test_gradcheck_features_depth_pose_intrinsics() -> None:
    depth, intrinsics, pose, shift = _scene(batch=1, frames=1, size=(3, 4), seed=4, dtype=torch.float64)
    depth = depth.clamp_min(0.5)  # every pixel valid: no cell set change under the finite differences
    features = torch.randn(1, 1, 2, 3, 4, dtype=torch.float64, requires_grad=True)
    xi = torch.zeros(1, 6, dtype=torch.float64, requires_grad=True)
    depth = depth.requires_grad_(True)
    intrinsics = intrinsics.requires_grad_(True)

    def run(features, depth, xi, intrinsics):
        corrected = pose @ Se3.exp(xi).matrix()[None]
        out = soft_project_to_map(
            features, depth, intrinsics, corrected, shift, (30, 30), SoftRule(0.1, tau=0.05, threshold=0.0)
        )
        return out.values, out.mass[out.mass.detach() > 0]  # the reached cells: fewer outputs to check

    assert torch.autograd.gradcheck(run, (features, depth, xi, intrinsics), eps=1e-6, atol=1e-5)


def test_gradients_reach_every_input_in_float32() -> None:
    depth, intrinsics, pose, shift = _scene()
    depth = depth.requires_grad_(True)
    pose = pose.clone().requires_grad_(True)
    features = torch.randn(2, 3, 4, 6, 8, requires_grad=True)
    out = soft_project_to_map(features, depth, intrinsics, pose, shift, MAP, RULE)
    (out.values.square().sum() + out.mass.sum()).backward()
    for grad in (features.grad, depth.grad, pose.grad):
        assert grad is not None and bool(torch.isfinite(grad).all()) and bool((grad != 0).any())


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        ({"tau": -1.0}, ValueError, "tau must be"),
        ({"weights": "cubic"}, ValueError, "'bilinear' or 'nearest'"),
        ({"threshold": 1.0}, ValueError, r"threshold must be in \[0, 1\)"),
        ({"pixels": "half"}, ValueError, "pixels must be"),
        ({"map_size": (0, 3)}, ValueError, "map_size"),
        ({"resolution": 0.0}, ValueError, "resolution"),
    ],
)
def test_bad_options(change: dict, error: type, match: str) -> None:
    depth, intrinsics, pose, shift = _scene()
    options = {"map_size": MAP, "resolution": RES, **change}
    with pytest.raises(error, match=match):
        SoftProjector(**options)(torch.zeros(2, 3, 4, 6, 8), depth, intrinsics, pose, shift)


def test_bad_tensors() -> None:
    depth, intrinsics, pose, shift = _scene()
    features = torch.zeros(2, 3, 4, 6, 8)
    with pytest.raises(ValueError, match=r"features must have shape \(B, T, C, h, w\)"):
        soft_project_to_map(features[0], depth, intrinsics, pose, shift, MAP, RULE)
    with pytest.raises(ValueError, match="T mismatch"):
        soft_project_to_map(features, depth[:, :2], intrinsics, pose, shift, MAP, RULE)
    with pytest.raises(ValueError, match="NaN"):
        soft_project_to_map(features, depth.clone().fill_(float("nan")), intrinsics, pose, shift, MAP, RULE)
    with pytest.raises(ValueError, match="not a rigid"):
        soft_project_to_map(features, depth, intrinsics, pose * 2, shift, MAP, RULE)
    splat = soft_splat(depth[:, 0], intrinsics, pose[:, 0], shift, MAP, RULE)
    with pytest.raises(ValueError, match="features must be finite"):
        splat_features(torch.full((2, 4, 6, 8), float("nan")), splat)
    with pytest.raises(ValueError, match="N mismatch"):
        splat_features(features[0], splat)
