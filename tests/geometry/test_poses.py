"""Habitat sensor states <-> OpenCV camera-to-world poses."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.geometry import camera_to_world_to_habitat, habitat_to_camera_to_world

S = math.sqrt(0.5)


def test_identity_rotation_looks_down_world_minus_z() -> None:
    pose = habitat_to_camera_to_world(torch.tensor([0.0, 1.25, 0.0]), torch.tensor([0.0, 0.0, 0.0, 1.0]))
    expected = torch.tensor(
        [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.25], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )
    torch.testing.assert_close(pose, expected)
    # OpenCV optical axis (camera +z) is world -Z, image "down" (camera +y) is world -Y.
    torch.testing.assert_close(pose[:3, 2], torch.tensor([0.0, 0.0, -1.0]))
    torch.testing.assert_close(pose[:3, 1], torch.tensor([0.0, -1.0, 0.0]))


def test_yaw_90_looks_down_world_minus_x() -> None:
    # +90 deg about world +Y, Habitat order (x, y, z, w).
    pose = habitat_to_camera_to_world(torch.tensor([1.0, 1.25, 2.0]), torch.tensor([0.0, S, 0.0, S]))
    rotation = torch.tensor([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])
    torch.testing.assert_close(pose[:3, :3], rotation)
    torch.testing.assert_close(pose[:3, 3], torch.tensor([1.0, 1.25, 2.0]))


def test_round_trip_batched_float64() -> None:
    generator = torch.Generator().manual_seed(0)
    positions = torch.randn(2, 5, 3, generator=generator, dtype=torch.float64)
    quaternions = torch.nn.functional.normalize(
        torch.randn(2, 5, 4, generator=generator, dtype=torch.float64), dim=-1
    )
    quaternions = torch.where(quaternions[..., 3:] < 0, -quaternions, quaternions)  # canonical w >= 0
    pose = habitat_to_camera_to_world(positions, quaternions)
    assert pose.shape == (2, 5, 4, 4)
    eye = torch.eye(3, dtype=torch.float64).expand(2, 5, 3, 3)
    torch.testing.assert_close(pose[..., :3, :3].transpose(-1, -2) @ pose[..., :3, :3], eye)
    back_positions, back_quaternions = camera_to_world_to_habitat(pose)
    torch.testing.assert_close(back_positions, positions)
    torch.testing.assert_close(back_quaternions, quaternions)


def test_inverse_returns_non_negative_w() -> None:
    pose = habitat_to_camera_to_world(torch.zeros(3), torch.tensor([0.0, -S, 0.0, -S]))  # same as +S
    _, quaternion = camera_to_world_to_habitat(pose)
    torch.testing.assert_close(quaternion, torch.tensor([0.0, S, 0.0, S]))


def test_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"rotations must have shape \(\.\.\., 4\), got \(2, 3\)"):
        habitat_to_camera_to_world(torch.zeros(2, 3), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="same leading shape"):
        habitat_to_camera_to_world(torch.zeros(2, 3), torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"pose must have shape \(\.\.\., 4, 4\), got \(3, 3\)"):
        camera_to_world_to_habitat(torch.eye(3))
