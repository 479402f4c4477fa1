"""The equirectangular camera model on hand-computed points (angles, rays, both depth kinds, round trip) and
the projectors' ``camera="equirect"``."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.geometry import (
    MapProjector,
    SoftProjector,
    SoftRule,
    camera_points_to_equirect,
    camera_to_world,
    check_camera,
    equirect_angles,
    equirect_directions,
    equirect_rays,
    equirect_to_camera_points,
    project_to_map,
    soft_project_to_map,
)

PI = math.pi


def test_angles_at_pixel_centres() -> None:
    # 3 x 6: columns every 60 degrees from -150, rows at +60, 0, -60 degrees
    longitude, latitude = equirect_angles(3, 6, dtype=torch.float64)
    expected_lon = torch.tensor([-5, -3, -1, 1, 3, 5], dtype=torch.float64) * PI / 6
    torch.testing.assert_close(longitude, expected_lon.expand(3, 6))
    torch.testing.assert_close(
        latitude, torch.tensor([PI / 3, 0, -PI / 3], dtype=torch.float64)[:, None].expand(3, 6)
    )


@pytest.mark.parametrize(
    ("longitude", "latitude", "ray"),
    [
        (0.0, 0.0, (0.0, 0.0, 1.0)),  # straight ahead: +z
        (-PI / 2, 0.0, (-1.0, 0.0, 0.0)),  # straight left: -x
        (PI / 2, 0.0, (1.0, 0.0, 0.0)),  # straight right: +x
        (-PI, 0.0, (0.0, 0.0, -1.0)),  # behind: -z (the image's left edge)
        (0.0, PI / 2, (0.0, -1.0, 0.0)),  # straight up: -y (y points down)
        (PI / 4, -PI / 4, (0.5, math.sqrt(0.5), 0.5)),  # down and to the front right
    ],
)
def test_directions_of_hand_computed_angles(longitude: float, latitude: float, ray: tuple) -> None:
    out = equirect_directions(
        torch.tensor(longitude, dtype=torch.float64), torch.tensor(latitude, dtype=torch.float64)
    )
    torch.testing.assert_close(out, torch.tensor(ray, dtype=torch.float64))


def test_range_depth_points_ahead_left_right_up() -> None:
    # odd width: the centre column looks straight ahead
    ahead = torch.zeros(1, 1, 3, 5)
    ahead[0, 0, 1, 2] = 2.0
    torch.testing.assert_close(equirect_to_camera_points(ahead)[0, 0, 1, 2], torch.tensor([0.0, 0.0, 2.0]))
    # width 6: columns 1 and 4 look straight left and right; row 0 of height 3 looks up at 60 degrees
    depth = torch.zeros(1, 1, 3, 6)
    depth[0, 0, 1, 1], depth[0, 0, 1, 4], depth[0, 0, 0, 4] = 3.0, 1.5, 2.0
    points = equirect_to_camera_points(depth)[0, 0]
    torch.testing.assert_close(points[1, 1], torch.tensor([-3.0, 0.0, 0.0]))
    torch.testing.assert_close(points[1, 4], torch.tensor([1.5, 0.0, 0.0]))
    torch.testing.assert_close(points[0, 4], torch.tensor([1.0, -math.sqrt(3.0), 0.0]))
    # no depth: the camera centre
    assert torch.equal(points[2, 0], torch.zeros(3))


def test_z_depth_is_the_points_z_and_undefined_sideways() -> None:
    # 3 x 6: column 3 at +30 degrees, row 0 at +60 degrees; columns 1 and 4 look sideways, 0 and 5 behind
    depth = torch.ones(1, 1, 3, 6, dtype=torch.float64)
    points = equirect_to_camera_points(depth, depth_kind="z")[0, 0]
    forward = torch.tensor([False, False, True, True, False, False])
    torch.testing.assert_close(points[..., 2], forward.to(torch.float64).expand(3, 6))
    # ray (cos 60 sin 30, -sin 60, cos 60 cos 30) scaled to z = 1
    torch.testing.assert_close(
        points[0, 3],
        torch.tensor([math.tan(PI / 6), -math.sqrt(3.0) / math.cos(PI / 6), 1.0], dtype=torch.float64),
    )
    assert torch.equal(points[:, ~forward], torch.zeros(3, 4, 3, dtype=torch.float64))
    ranged = equirect_to_camera_points(depth, depth_kind="range")[0, 0]
    torch.testing.assert_close(torch.linalg.vector_norm(ranged, dim=-1), depth[0, 0])


def test_round_trip_pixels_and_range() -> None:
    height, width = 8, 16
    generator = torch.Generator().manual_seed(0)
    depth = 0.5 + 4 * torch.rand(1, 2, height, width, generator=generator, dtype=torch.float64)
    points = equirect_to_camera_points(depth)
    pixels, distance = camera_points_to_equirect(points, (height, width))
    v, u = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    centres = torch.stack([u, v], dim=-1).to(torch.float64) + 0.5
    torch.testing.assert_close(pixels, centres.expand_as(pixels))
    torch.testing.assert_close(distance, depth)
    rays = equirect_rays(height, width, dtype=torch.float64)
    torch.testing.assert_close(
        torch.linalg.vector_norm(rays, dim=-1), torch.ones(height, width, dtype=torch.float64)
    )
    # points just left and right of straight behind land on the left and right edges
    behind, _ = camera_points_to_equirect(
        torch.tensor([[-1e-3, 0.0, -1.0], [1e-3, 0.0, -1.0]], dtype=torch.float64), (height, width)
    )
    assert 0 < float(behind[0, 0]) < 0.01 and width - 0.01 < float(behind[1, 0]) < width
    assert behind[:, 1].tolist() == [height / 2, height / 2]


def test_bad_input_says_what_to_pass() -> None:
    with pytest.raises(ValueError, match=r"depth must have shape \(B, T, H, W\)"):
        equirect_to_camera_points(torch.ones(3, 6))
    with pytest.raises(ValueError, match="depth_kind must be 'range'"):
        equirect_to_camera_points(torch.ones(1, 1, 3, 6), depth_kind="ray")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="camera must be one of"):
        check_camera("fisheye")


def _level_pose(x: float, height: float, z: float, yaw: float) -> torch.Tensor:
    """(1, 1, 4, 4) float64 pose of a level camera at (x, height, z) looking along (sin yaw, 0, cos yaw)."""
    sin, cos = math.sin(yaw), math.cos(yaw)
    rotation = torch.tensor([[-cos, 0.0, sin], [0.0, -1.0, 0.0], [sin, 0.0, cos]], dtype=torch.float64)
    pose = torch.eye(4, dtype=torch.float64)
    pose[:3, :3], pose[:3, 3] = rotation, torch.tensor([x, height, z], dtype=torch.float64)
    return pose[None, None]


def test_projectors_unproject_panoramas_along_their_rays() -> None:
    # a panorama 1 m above the floor, looking along +x; ranges that put every pixel below the horizon on the
    # floor (range = 1 / sin(-lat)), none above it
    height, width = 16, 32
    _, latitude = equirect_angles(height, width, dtype=torch.float64)
    depth = torch.where(latitude < 0, 1 / torch.sin(-latitude).clamp_min(1e-3), 0).clamp_max(10.0)[None, None]
    pose = _level_pose(2.0, 1.0, 2.0, PI / 2)
    shift = torch.zeros(1, 3, dtype=torch.float64)
    unused = torch.full((3, 3), 5.0, dtype=torch.float64)  # any finite (3, 3): equirect reads no intrinsics
    projection = MapProjector((40, 40), 0.1, camera="equirect")(depth, unused, pose, shift)
    expected = camera_to_world(equirect_to_camera_points(depth), pose)
    torch.testing.assert_close(projection.points, expected)
    floor = projection.points[projection.inlier]
    torch.testing.assert_close(floor[:, 1], torch.zeros_like(floor[:, 1]), rtol=0, atol=1e-9)
    # the pixel straight ahead and below the horizon lands in front of the camera (+x), the one at the left
    # edge (behind) at -x: the panorama sees all around
    column = projection.points[0, 0, -1, :, 0] - 2.0
    assert float(column[width // 2]) > 0 and float(column[0]) < 0
    assert projection.observed.sum() > 100
    # the soft projector's hard limit picks the same winners on the same cells
    features = torch.randn(1, 1, 3, height, width, dtype=torch.float64)
    rule = SoftRule(0.1, tau=0.0, weights="nearest", pixels="image", camera="equirect")
    soft = soft_project_to_map(features, depth, unused, pose, shift, (40, 40), rule)
    assert torch.equal(soft.observed, projection.observed)
    soft_module = SoftProjector((40, 40), 0.1, tau=0.0, weights="nearest", pixels="image", camera="equirect")
    assert soft_module.camera == "equirect" and "camera='equirect'" in repr(soft_module)
    assert torch.equal(soft_module(features, depth, unused, pose, shift).observed, projection.observed)
    # the same depth read as pinhole z-depth lands elsewhere
    pinhole = project_to_map(depth, torch.eye(3, dtype=torch.float64), pose, shift, (40, 40), 0.1)
    assert not torch.equal(pinhole.observed, projection.observed)
