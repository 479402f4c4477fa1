"""Trajectories: free space only, Habitat-like steps and turns, level OpenCV poses."""

from __future__ import annotations

import math

import torch

from t4m.world import pose_from_yaw, random_walk


def _distance_to_boxes(x: float, z: float, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    dx = torch.clamp(torch.maximum(lo[:, 0] - x, x - hi[:, 0]), min=0)
    dz = torch.clamp(torch.maximum(lo[:, 2] - z, z - hi[:, 2]), min=0)
    return torch.hypot(dx, dz)


def test_walk_stays_in_free_space_with_step_and_turn_sizes(scenes) -> None:
    for index, scene in enumerate(scenes):
        walk = random_walk(scene, 40, torch.Generator().manual_seed(index))
        obstacles = (scene.hi[:, 1] > 0.01) & ~scene.ceiling  # all but floor, rugs and ceiling
        lo, hi = scene.lo[obstacles], scene.hi[obstacles]
        for x, y, z in walk.positions.tolist():
            assert abs(y - 1.25) < 1e-6
            assert float(_distance_to_boxes(x, z, lo, hi).min()) >= 0.2
        steps = (walk.positions[1:] - walk.positions[:-1]).norm(dim=-1)
        turns = (walk.yaw[1:] - walk.yaw[:-1]).abs()
        moved, turned = (steps - 0.1).abs() < 1e-5, (turns - math.radians(9)).abs() < 1e-5
        assert bool((moved ^ turned).all())  # one action per frame: a 0.1 m step or a 9 degree turn
        assert bool((steps[~moved] < 1e-6).all()) and bool((turns[~turned] < 1e-6).all())
        assert int(moved.sum()) > 0


def test_walk_is_deterministic(scenes) -> None:
    a = random_walk(scenes[0], 10, torch.Generator().manual_seed(3))
    b = random_walk(scenes[0], 10, torch.Generator().manual_seed(3))
    assert torch.equal(a.pose, b.pose)


def test_pose_from_yaw_is_a_level_opencv_camera() -> None:
    yaw = torch.tensor([0.0, math.pi / 2, 1.0])
    pose = pose_from_yaw(torch.zeros(3, 3), yaw)
    rotation = pose[:, :3, :3]
    torch.testing.assert_close(rotation.transpose(1, 2) @ rotation, torch.eye(3).expand(3, 3, 3))
    torch.testing.assert_close(torch.linalg.det(rotation), torch.ones(3))
    torch.testing.assert_close(rotation[:, :, 1], torch.tensor([0.0, -1.0, 0.0]).expand(3, 3))  # image down
    torch.testing.assert_close(rotation[1, :, 2], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6, rtol=0)
