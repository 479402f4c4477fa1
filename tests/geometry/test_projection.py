"""Unprojection, map cells and max-height winners, on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.geometry import (
    MapProjector,
    camera_to_world,
    depth_to_camera_points,
    depth_to_world_points,
    habitat_to_camera_to_world,
    project_to_map,
    top_down_labels,
    world_to_cells,
)

S = math.sqrt(0.5)
# fx = fy = 2, cx = cy = 2 on a 4x4 image: pixel u has ray x = (u + 0.5 - 2) / 2.
K4 = torch.tensor([[2.0, 0.0, 2.0], [0.0, 2.0, 2.0], [0.0, 0.0, 1.0]], dtype=torch.float64)


def habitat_pose(position: tuple[float, float, float], quaternion_xyzw: tuple[float, ...]) -> torch.Tensor:
    """(1, 1, 4, 4) float64 camera-to-world pose of one Habitat sensor state."""
    positions = torch.tensor(position, dtype=torch.float64)
    rotations = torch.tensor(quaternion_xyzw, dtype=torch.float64)
    return habitat_to_camera_to_world(positions, rotations)[None, None]


UPRIGHT = habitat_pose((0.0, 1.25, 0.0), (0.0, 0.0, 0.0, 1.0))  # looks down world -Z, eye at Y = 1.25
PLANE = torch.ones(1, 1, 4, 4, dtype=torch.float64)  # fronto-parallel plane at 1 m
# World points of PLANE seen from UPRIGHT: X = (u - 1.5) / 2, Y = 1.25 - (v - 1.5) / 2, Z = -1.
PLANE_X = torch.tensor([-0.75, -0.25, 0.25, 0.75], dtype=torch.float64)
PLANE_Y = torch.tensor([2.0, 1.5, 1.0, 0.5], dtype=torch.float64)
# With this shift and 0.5 m cells, pixel column u lands in map column u and every pixel in map row 2.
SHIFT = torch.tensor([[-0.75, 0.0, -2.0]], dtype=torch.float64)


def test_camera_points_use_pixel_centres() -> None:
    points = depth_to_camera_points(2.0 * PLANE, K4)
    assert points.shape == (1, 1, 4, 4, 3)
    torch.testing.assert_close(points[0, 0, 0, 0], torch.tensor([-1.5, -1.5, 2.0], dtype=torch.float64))
    torch.testing.assert_close(points[0, 0, 2, 3], torch.tensor([1.5, 0.5, 2.0], dtype=torch.float64))


def test_fronto_parallel_plane_world_points_and_cells() -> None:
    points = depth_to_world_points(PLANE, K4, UPRIGHT)[0, 0]
    torch.testing.assert_close(points[..., 0], PLANE_X.expand(4, 4))
    torch.testing.assert_close(points[..., 1], PLANE_Y[:, None].expand(4, 4))
    torch.testing.assert_close(points[..., 2], torch.full((4, 4), -1.0, dtype=torch.float64))

    result = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (4, 4), resolution=0.5, ceiling_margin=0.5)
    # Top row (Y = 2.0 > 1.25 + 0.5) is ceiling; the highest remaining pixel of each column (v = 1) wins.
    expected_inlier = torch.ones(4, 4, dtype=torch.bool)
    expected_inlier[0] = False
    assert torch.equal(result.inlier[0, 0], expected_inlier)
    expected = torch.full((16,), -1, dtype=torch.long)
    expected[8:12] = torch.tensor([4, 5, 6, 7])  # cells (2, u) <- pixels v * W + u = 4 + u
    assert torch.equal(result.indices[0, 0], expected)
    observed = torch.zeros(4, 4, dtype=torch.bool)
    observed[2] = True
    assert torch.equal(result.observed[0], observed)


def test_ceiling_clip_margin() -> None:
    raised = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (4, 4), resolution=0.5, ceiling_margin=1.0)
    assert bool(raised.inlier.all())
    assert raised.indices[0, 0, 8:12].tolist() == [0, 1, 2, 3]  # now the top row (Y = 2.0) is highest
    lowered = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (4, 4), resolution=0.5, ceiling_margin=-0.5)
    assert lowered.inlier[0, 0].any(dim=1).tolist() == [False, False, False, True]  # only Y = 0.5 <= 0.75
    assert lowered.indices[0, 0, 8:12].tolist() == [12, 13, 14, 15]


def test_outside_map_and_missing_depth_never_win() -> None:
    narrow = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (4, 3), resolution=0.5)
    assert not bool(narrow.inlier[0, 0, :, 3].any())  # map column 3 does not exist
    assert narrow.indices[0, 0, 6:9].tolist() == [4, 5, 6]
    short = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (2, 4), resolution=0.5)  # map row 2 does not exist
    assert not bool(short.inlier.any()) and not bool(short.observed.any())
    assert bool((short.indices == -1).all())
    holes = PLANE.clone()
    holes[0, 0, 1, 2] = 0.0  # the would-be winner of map column 2 has no depth
    result = project_to_map(holes, K4, UPRIGHT, SHIFT, (4, 4), resolution=0.5)
    assert not bool(result.inlier[0, 0, 1, 2])
    assert result.indices[0, 0, 8:12].tolist() == [4, 5, 10, 7]


def test_higher_pixel_wins_and_ties_go_to_highest_index() -> None:
    # 1 m cells, shift x = -1: columns (X + 1) = 0.25, 0.75, 1.25, 1.75 -> 0, 1, 1, 2; row round(1) = 1.
    shift = torch.tensor([[-1.0, 0.0, -2.0]], dtype=torch.float64)
    result = project_to_map(PLANE, K4, UPRIGHT, shift, (3, 3), resolution=1.0)
    # Pixels 5 and 6 (v = 1, u = 1, 2) tie in cell (1, 1) at Y = 1.5; the higher index wins.
    assert result.indices[0, 0].tolist() == [-1, -1, -1, 4, 6, 7, -1, -1, -1]
    holes = PLANE.clone()
    holes[0, 0, 1, 2] = 0.0  # drop pixel 6: pixel 5 (Y = 1.5) beats the later pixels 9, 10 (Y = 1.0)
    assert project_to_map(holes, K4, UPRIGHT, shift, (3, 3), resolution=1.0).indices[0, 0, 4].item() == 5


def test_rotated_translated_pose_hand_computed_point_and_cell() -> None:
    # Habitat sensor at (1, 1.25, 2) yawed +90 deg about +Y: looks down world -X, image right = world -Z.
    pose = habitat_pose((1.0, 1.25, 2.0), (0.0, S, 0.0, S))
    k = torch.tensor([[2.0, 0.0, 3.0], [0.0, 2.0, 2.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    depth = torch.zeros(1, 1, 4, 6, dtype=torch.float64)
    depth[0, 0, 2, 3] = 2.0  # pixel (u=3, v=2): ray (0.25, 0.25, 1) -> camera point (0.5, 0.5, 2)
    shift = torch.tensor([[-2.0, 0.0, 0.0]], dtype=torch.float64)
    result = project_to_map(depth, k, pose, shift, (5, 5), resolution=0.5)
    # world = p + 0.5 * right(0,0,-1) + 0.5 * down(0,-1,0) + 2 * forward(-1,0,0) = (-1, 0.75, 1.5)
    torch.testing.assert_close(
        result.points[0, 0, 2, 3], torch.tensor([-1.0, 0.75, 1.5], dtype=torch.float64)
    )
    # col = (-1 + 2) / 0.5 = 2, row = 1.5 / 0.5 = 3 -> cell 3 * 5 + 2 = 17; pixel 2 * 6 + 3 = 15.
    expected = torch.full((25,), -1, dtype=torch.long)
    expected[17] = 15
    assert torch.equal(result.indices[0, 0], expected)
    assert result.inlier.sum().item() == 1 and result.observed.sum().item() == 1


def _reference_winners(points: torch.Tensor, inlier: torch.Tensor, shift: torch.Tensor, size, res) -> list:
    """Loop-based winners per (b, t) for comparison: greatest Y, ties -> highest pixel index."""
    batch, frames = inlier.shape[:2]
    out = []
    for b in range(batch):
        for t in range(frames):
            best: dict[int, tuple[float, int]] = {}
            flat_points, flat_inlier = points[b, t].reshape(-1, 3), inlier[b, t].reshape(-1)
            for i in range(flat_points.shape[0]):
                if not flat_inlier[i]:
                    continue
                x, y, z = flat_points[i].tolist()
                cell = round((z - shift[b, 2].item()) / res) * size[1] + round((x - shift[b, 0].item()) / res)
                if cell not in best or (y, i) >= best[cell]:
                    best[cell] = (y, i)
            winners = [-1] * (size[0] * size[1])
            for cell, (_, i) in best.items():
                winners[cell] = i
            out.append(winners)
    return out


def test_batched_matches_per_frame_and_reference() -> None:
    generator = torch.Generator().manual_seed(3)
    batch, frames, size, res = 2, 3, (6, 7), 0.25
    depth = 0.5 + 2.0 * torch.rand(batch, frames, 5, 6, generator=generator)
    depth[depth < 0.8] = 0.0
    yaw = torch.rand(batch, frames, generator=generator) * 2 * math.pi
    quaternions = torch.stack(
        [torch.zeros_like(yaw), torch.sin(yaw / 2), torch.zeros_like(yaw), torch.cos(yaw / 2)], dim=-1
    )
    positions = torch.rand(batch, frames, 3, generator=generator) * 0.5 + torch.tensor([0.0, 1.25, 0.0])
    pose = habitat_to_camera_to_world(positions, quaternions)
    k = torch.tensor(
        [[[3.0, 0.0, 3.0], [0.0, 3.0, 2.5], [0.0, 0.0, 1.0]], [[4.0, 0.0, 3.0], [0.0, 4.0, 2.5], [0, 0, 1]]]
    )
    shift = torch.tensor([[-0.8, 0.0, -0.8], [-0.7, 0.0, -0.9]])
    result = MapProjector(size, resolution=res)(depth, k, pose, shift)
    assert result.indices.shape == (batch, frames, size[0] * size[1]) and result.indices.dtype == torch.long
    assert result.observed.shape == (batch, *size) and result.points.shape == (batch, frames, 5, 6, 3)
    assert bool(result.inlier.any()) and bool((result.indices == -1).any())
    assert result.indices.flatten(0, 1).tolist() == _reference_winners(
        result.points, result.inlier, shift, size, res
    )
    for b in range(batch):
        for t in range(frames):
            single = project_to_map(
                depth[b : b + 1, t : t + 1], k[b], pose[b : b + 1, t : t + 1], shift[b : b + 1], size, res
            )
            assert torch.equal(single.indices[0, 0], result.indices[b, t])
    assert torch.equal(result.observed, (result.indices >= 0).any(dim=1).reshape(batch, *size))
    as_double = project_to_map(depth.double(), k, pose.double(), shift, size, res)
    assert as_double.points.dtype == torch.float64
    assert torch.equal(as_double.inlier, result.inlier)


def test_world_to_cells_rounding_and_inside() -> None:
    points = torch.tensor([[[0.0, 5.0, 0.0], [0.26, 0.0, 0.74], [-0.3, 0.0, 0.0], [1e30, 0.0, -1e30]]])
    rows, cols, inside = world_to_cells(points, torch.zeros(1, 3), (3, 4), 0.5)
    assert rows.tolist() == [[0, 1, 0, -5]] and cols[0, :3].tolist() == [0, 1, -1]
    assert inside.tolist() == [[True, True, False, False]]


def test_top_down_labels_over_frames() -> None:
    # Two frames, 1x2 pixels each, 1 m cells in a 1x2 map, shift 0.
    points = torch.tensor(
        [[[[[0.0, 0.5, 0.0], [1.0, 2.0, 0.0]]], [[[0.1, 1.0, 0.0], [1.0, 2.0, 0.0]]]]]
    )  # (1, 2, 1, 2, 3)
    labels = torch.tensor([[[[3, 4]], [[7, 9]]]])
    inlier = torch.ones(1, 2, 1, 2, dtype=torch.bool)
    out = top_down_labels(points, inlier, labels, torch.zeros(1, 3), (1, 2), resolution=1.0)
    assert out.tolist() == [[7, 9]]  # cell 0: frame 1 is higher; cell 1: tie -> latest frame
    inlier[0, 1, 0, 0] = False
    out = top_down_labels(points, inlier, labels, torch.zeros(1, 3), (1, 2), resolution=1.0)
    assert out.tolist() == [[3, 9]]
    shifted = top_down_labels(points, inlier, labels, torch.tensor([[0.6, 0.0, 0.0]]), (1, 2), 1.0)
    assert shifted.tolist() == [[9, -1]]  # X = 0 now rounds to column -1 (outside), X = 1 to column 0


def test_top_down_labels_agrees_with_projection_for_one_frame() -> None:
    result = project_to_map(PLANE, K4, UPRIGHT, SHIFT, (4, 4), resolution=0.5)
    labels = torch.arange(16).reshape(1, 1, 4, 4) + 100
    out = top_down_labels(result.points, result.inlier, labels, SHIFT, (4, 4), 0.5)
    expected = torch.where(result.indices[:, 0] >= 0, result.indices[:, 0] + 100, -1)
    assert torch.equal(out, expected)


def test_gradients_reach_depth_and_pose() -> None:
    depth = (1.0 + torch.rand(1, 2, 2, 3, dtype=torch.float64)).requires_grad_()
    pose = habitat_to_camera_to_world(
        torch.tensor([[[0.1, 1.2, 0.3], [0.0, 1.25, -0.2]]], dtype=torch.float64),
        torch.tensor([[[0.0, 0.3, 0.0, 0.95], [0.1, 0.2, 0.0, 0.97]]], dtype=torch.float64),
    ).requires_grad_()
    assert torch.autograd.gradcheck(lambda d, p: depth_to_world_points(d, K4, p), (depth, pose))
    result = project_to_map(depth, K4, pose, torch.zeros(1, 3, dtype=torch.float64), (4, 4), 0.5)
    result.points.square().sum().backward()
    for grad in (depth.grad, pose.grad):
        assert grad is not None and bool(torch.isfinite(grad).all()) and bool((grad != 0).any())


def _good_inputs() -> dict:
    return {
        "depth": PLANE,
        "intrinsics": K4,
        "pose": UPRIGHT,
        "world_shift": SHIFT,
        "map_size": (4, 4),
        "resolution": 0.5,
    }


@pytest.mark.parametrize(
    ("override", "error", "match"),
    [
        (
            {"depth": PLANE.clone().fill_(float("nan"))},
            ValueError,
            "depth has 16 NaN, 0 infinite and 0 negative",
        ),
        ({"depth": -PLANE}, ValueError, "16 negative values"),
        ({"depth": PLANE[0]}, ValueError, r"depth must have shape \(B, T, H, W\), got \(1, 4, 4\)"),
        ({"pose": UPRIGHT[0]}, ValueError, r"pose must have shape \(B, T, 4, 4\), got \(1, 4, 4\)"),
        ({"pose": UPRIGHT[..., :3, :]}, ValueError, r"got \(1, 1, 3, 4\)"),
        ({"pose": UPRIGHT.expand(1, 2, 4, 4)}, ValueError, "T mismatch: pose has T=2 but depth has T=1"),
        ({"pose": UPRIGHT.expand(2, 1, 4, 4)}, ValueError, "B mismatch: pose has B=2 but depth has B=1"),
        ({"intrinsics": K4[:2]}, ValueError, r"intrinsics must have shape \(3, 3\), got \(2, 3\)"),
        ({"intrinsics": K4.expand(3, 3, 3)}, ValueError, "B mismatch: intrinsics has B=3 but depth has B=1"),
        ({"world_shift": SHIFT[0]}, ValueError, r"world_shift must have shape \(B, 3\), got \(3,\)"),
        ({"map_size": (4, 0)}, ValueError, "map_size must be two positive ints"),
        ({"map_size": 4}, ValueError, "map_size must be two positive ints"),
        ({"resolution": 0.0}, ValueError, "resolution must be a finite number > 0"),
        ({"resolution": -0.02}, ValueError, "resolution must be a finite number > 0"),
    ],
)
def test_bad_inputs_raise_informative_errors(override: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        project_to_map(**{**_good_inputs(), **override})


def test_other_entry_points_check_inputs() -> None:
    with pytest.raises(ValueError, match="T mismatch"):
        camera_to_world(torch.zeros(1, 2, 2, 2, 3), torch.eye(4).expand(1, 3, 4, 4))
    with pytest.raises(ValueError, match="B mismatch: world_shift has B=2 but points has B=1"):
        world_to_cells(torch.zeros(1, 5, 3), torch.zeros(2, 3), (4, 4), 0.5)
    with pytest.raises(ValueError, match=r"labels must have shape \(B, T, H, W\)"):
        top_down_labels(
            torch.zeros(1, 1, 2, 2, 3),
            torch.ones(1, 1, 2, 2, dtype=torch.bool),
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.zeros(1, 3),
            (2, 2),
            1.0,
        )
    with pytest.raises(ValueError, match="ceiling_margin must be a real number"):
        MapProjector((4, 4), ceiling_margin=float("nan"))


def test_projector_module_repr_and_defaults() -> None:
    projector = MapProjector((250, 250))
    assert projector.resolution == 0.02 and projector.ceiling_margin == 0.5
    assert "map_size=(250, 250)" in repr(projector)
    assert len(list(projector.parameters())) == 0


def _bmm_transform_points(pose: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """kornia's transform_points as releases before 0.9.2 computed it: a bmm that autocast may run in bf16."""
    homogeneous = torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)
    return (homogeneous @ pose.transpose(-1, -2))[..., :3]


@pytest.mark.parametrize("old_kornia", [False, True])
def test_cells_far_from_the_origin_do_not_move_under_bf16_autocast(monkeypatch, old_kornia: bool) -> None:
    if old_kornia:
        monkeypatch.setattr("t4m.geometry.projection.transform_points", _bmm_transform_points)
    pose = habitat_pose((12.3, 1.25, -11.7), (0.0, math.sin(0.3), 0.0, math.cos(0.3))).float()
    depth = torch.linspace(0.5, 3.0, 8 * 8).view(1, 1, 8, 8)
    intrinsics = torch.tensor([[4.0, 0.0, 4.0], [0.0, 4.0, 4.0], [0.0, 0.0, 1.0]])
    shift = torch.tensor([[10.0, 0.0, -14.0]])
    expected = project_to_map(depth, intrinsics, pose, shift, (250, 250), resolution=0.02)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        result = project_to_map(depth, intrinsics, pose, shift, (250, 250), resolution=0.02)
        points = depth_to_world_points(depth.bfloat16(), intrinsics, pose)
    assert expected.inlier.any() and result.points.dtype == points.dtype == torch.float32
    assert torch.equal(result.indices, expected.indices) and torch.equal(result.points, expected.points)
    torch.testing.assert_close(points, expected.points, atol=0.01, rtol=0)  # bf16 depth: within a cell
