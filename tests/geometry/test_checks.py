"""Input validation helpers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from t4m.geometry import (
    check_depth,
    check_dim_match,
    check_intrinsics,
    check_map_size,
    check_number,
    check_positive,
    check_rigid_pose,
    check_shape,
    depth_to_world_points,
    smnet_intrinsics,
)
from t4m.geometry.checks import checks_values, set_debug_checks


def test_check_shape_returns_named_sizes() -> None:
    assert check_shape(torch.zeros(2, 3, 4, 4), ("B", "T", 4, 4), "pose") == {"B": 2, "T": 3}
    assert check_shape(torch.zeros(5, 6, 3), ("...", 3), "points") == {}
    with pytest.raises(ValueError, match=r"pose must have shape \(B, T, 4, 4\), got \(2, 4, 4\); fix it"):
        check_shape(torch.zeros(2, 4, 4), ("B", "T", 4, 4), "pose", hint="fix it")
    with pytest.raises(ValueError, match=r"got \(2, 3\)"):
        check_shape(torch.zeros(2, 3), ("N", "N"), "square")
    with pytest.raises(TypeError, match=r"x must be a torch\.Tensor, got list"):
        check_shape([1, 2], ("N",), "x")


def test_check_dim_match() -> None:
    check_dim_match("T", "pose", 3, "depth", 3)
    with pytest.raises(ValueError, match="T mismatch: pose has T=2 but depth has T=3"):
        check_dim_match("T", "pose", 2, "depth", 3)


def test_check_depth_counts_each_problem() -> None:
    check_depth(torch.tensor([0.0, 1.0, 9.5]))
    bad = torch.tensor([float("nan"), -1.0, -2.0, float("inf"), 1.0])
    with pytest.raises(ValueError, match="1 NaN, 1 infinite and 2 negative values") as info:
        check_depth(bad)
    assert "nan_to_num" in str(info.value) and "metres" in str(info.value)
    with pytest.raises(TypeError, match="floating-point"):
        check_depth(torch.ones(3, dtype=torch.long))


def test_check_intrinsics() -> None:
    assert check_intrinsics(torch.eye(3)).shape == (1, 3, 3)
    assert check_intrinsics(torch.eye(3).expand(2, 3, 3), batch_size=2).shape == (2, 3, 3)
    assert check_intrinsics(torch.eye(3)[None], batch_size=4).shape == (1, 3, 3)
    with pytest.raises(ValueError, match=r"intrinsics must have shape \(3, 3\), got \(4, 4\)"):
        check_intrinsics(torch.eye(4))
    with pytest.raises(ValueError, match=r"got \(1, 2, 3, 3\)"):
        check_intrinsics(torch.eye(3).expand(1, 2, 3, 3))
    with pytest.raises(ValueError, match="B mismatch: intrinsics has B=2 but depth has B=3"):
        check_intrinsics(torch.eye(3).expand(2, 3, 3), batch_size=3)
    with pytest.raises(ValueError, match="finite"):
        check_intrinsics(torch.full((3, 3), float("nan")))


def test_scalar_checks() -> None:
    assert check_map_size((4, 5)) == (4, 5)
    assert check_map_size(torch.Size([2, 3])) == (2, 3)
    assert check_map_size(np.array([2, 3]).tolist()) == (2, 3)
    for bad in ((0, 4), (4,), (4.0, 4), 4, (True, 2), (2, 3, 4)):
        with pytest.raises(ValueError, match="map_size must be two positive ints"):
            check_map_size(bad)
    assert check_positive(0.02, "resolution") == 0.02
    for bad in (0, -1.0, float("inf"), float("nan"), "0.02", True):
        with pytest.raises(ValueError, match="resolution must be a finite number > 0"):
            check_positive(bad, "resolution")
    assert check_number(float("inf"), "ceiling_margin") == float("inf")
    with pytest.raises(ValueError, match="ceiling_margin must be a real number"):
        check_number(float("nan"), "ceiling_margin")


def _poses(batch: int = 2, frames: int = 3) -> torch.Tensor:
    angle = torch.linspace(0, 2, batch * frames).reshape(batch, frames)
    pose = torch.eye(4).repeat(batch, frames, 1, 1)
    pose[..., 0, 0], pose[..., 0, 2], pose[..., 2, 0], pose[..., 2, 2] = (
        angle.cos(),
        angle.sin(),
        -angle.sin(),
        angle.cos(),
    )
    pose[..., :3, 3] = torch.tensor([1.0, 1.5, -2.0])
    return pose


def test_rigid_poses_pass() -> None:
    pose = _poses()
    assert check_rigid_pose(pose) is pose


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p[..., :3, :3].mul_(1.1),  # scaled
        lambda p: p[..., 0, 1].add_(0.2),  # sheared
        lambda p: p[..., :3, 0].neg_(),  # mirrored: det -1
        lambda p: p[..., 3, 2].fill_(0.5),  # not a rigid motion's bottom row
    ],
)
def test_non_rigid_pose_is_refused_naming_the_frame(damage) -> None:
    pose = _poses()
    damage(pose[1, 2])
    with pytest.raises(
        ValueError, match=r"pose\[1, 2\] is not a rigid camera-to-world matrix.*1 of 6 frames"
    ):
        check_rigid_pose(pose)


def test_tiny_rounding_is_accepted_and_projection_refuses_a_scaled_pose() -> None:
    pose = _poses()
    pose[..., :3, :3] *= 1 + 1e-5
    check_rigid_pose(pose)
    pose[0, 1, :3, :3] *= 2
    depth = torch.ones(2, 3, 4, 5)
    with pytest.raises(ValueError, match=r"pose\[0, 1\]"):
        depth_to_world_points(depth, smnet_intrinsics(4, 5), pose)


def test_value_checks_run_off_the_cpu_only_in_debug_mode():
    # on an asynchronous device a value check waits for all queued work: shapes only, unless debugging
    lazy = torch.full((1, 1, 2, 2), float("nan"), device="meta")
    assert checks_values(torch.zeros(1)) and not checks_values(lazy)
    assert check_depth(lazy) is lazy and check_rigid_pose(2 * torch.eye(4, device="meta")).is_meta
    with pytest.raises(ValueError, match="NaN"):
        check_depth(torch.full((2,), float("nan")))
    try:
        set_debug_checks(True)
        assert checks_values(lazy)
    finally:
        set_debug_checks(False)
