"""Ray caster: hand-checked depths and labels, z-depth convention, culling equals brute force."""

from __future__ import annotations

import math

import torch

from t4m.geometry import depth_to_world_points, intrinsics_from_fov
from t4m.world import pose_from_yaw, render, scene_from_boxes
from t4m.world.raycast import camera_rays, cast_frames, intersect_boxes


def _camera(yaw: float = 0.0, x: float = 0.0, z: float = 0.0) -> torch.Tensor:
    return pose_from_yaw(torch.tensor([[x, 1.25, z]]), torch.tensor([yaw]))


def test_box_at_known_distance_has_hand_depth_and_label() -> None:
    # A wall-like box whose front face is the plane z = 2 m, in front of a camera at the origin looking +z.
    scene = scene_from_boxes(
        torch.tensor([[-5.0, -5.0, 2.0]]), torch.tensor([[5.0, 5.0, 2.5]]), torch.tensor([7])
    )
    k = intrinsics_from_fov(24, 32, math.radians(67.5))
    frames = render(scene, _camera(), k, 24, 32)
    # z-depth (not range along the ray): every pixel sees the plane at exactly 2 m.
    torch.testing.assert_close(frames.depth, torch.full((1, 24, 32), 2.0), atol=1e-5, rtol=0)
    assert bool((frames.label == 7).all())
    assert frames.rgb.dtype == torch.uint8 and frames.rgb.shape == (1, 24, 32, 3)


def test_small_box_covers_the_hand_computed_pixels_and_misses_give_zero() -> None:
    # Box x in [0, 0.5], y in [1.25, 1.75], z in [3, 4]; camera at (0, 1.25, 0) looking +z. OpenCV: image u
    # grows with camera x = world -x (looking +z, right is -x), v grows with camera y = world -y (down).
    scene = scene_from_boxes(
        torch.tensor([[0.0, 1.25, 3.0]]), torch.tensor([[0.5, 1.75, 4.0]]), torch.tensor([3])
    )
    k = torch.tensor([[50.0, 0.0, 50.0], [0.0, 50.0, 40.0], [0.0, 0.0, 1.0]])
    frames = render(scene, _camera(), k, 80, 100)
    hit = frames.depth[0] > 0
    # Hit where the pixel centre's ray meets z = 3 inside the face: (u + 0.5 - 50) / 50 * 3 in [-0.5, 0].
    us = torch.arange(100)
    vs = torch.arange(80)
    cam_x = (us + 0.5 - 50.0) / 50.0 * 3.0
    cam_y = (vs + 0.5 - 40.0) / 50.0 * 3.0
    expected = ((cam_y >= -0.5) & (cam_y <= 0.0))[:, None] & ((cam_x >= -0.5) & (cam_x <= 0.0))[None, :]
    assert torch.equal(hit, expected)
    torch.testing.assert_close(frames.depth[0][hit], torch.full((int(hit.sum()),), 3.0))
    assert bool((frames.label[0][hit] == 3).all()) and bool((frames.label[0][~hit] == 0).all())
    assert bool((frames.depth[0][~hit] == 0).all())


def test_depth_is_clamped_to_habitat_maximum() -> None:
    scene = scene_from_boxes(
        torch.tensor([[-50.0, -50.0, 12.0]]), torch.tensor([[50.0, 50.0, 13.0]]), torch.tensor([1])
    )
    frames = render(scene, _camera(), intrinsics_from_fov(6, 8, math.radians(67.5)), 6, 8)
    assert bool((frames.depth == 10.0).all())


def test_tiled_culling_matches_brute_force_and_points_lie_on_boxes(scenes) -> None:
    scene = scenes[1]
    rows, cols = torch.nonzero(scene.walkable, as_tuple=True)
    x = scene.grid_origin[0] + (float(cols[len(cols) // 2]) + 0.5) * scene.grid_resolution
    z = scene.grid_origin[1] + (float(rows[len(rows) // 2]) + 0.5) * scene.grid_resolution
    pose = pose_from_yaw(torch.tensor([[x, 1.25, z]] * 3), torch.tensor([0.3, 2.0, 4.1]))
    k = intrinsics_from_fov(30, 40, math.radians(67.5))
    origins, directions, tiled = cast_frames(scene.lo, scene.hi, pose, k, 30, 40, tile=8)
    brute = intersect_boxes(origins, directions, scene.lo, scene.hi)
    assert torch.equal(tiled.box, brute.box)
    torch.testing.assert_close(tiled.t, brute.t)
    frames = render(scene, pose, k, 30, 40)
    assert bool((frames.depth > 0).all())  # closed rooms: every ray hits something
    points = depth_to_world_points(frames.depth[None], k, pose[None])[0].reshape(-1, 3)
    box = brute.box
    lo, hi = scene.lo[box], scene.hi[box]
    inside = ((points >= lo - 1e-3) & (points <= hi + 1e-3)).all(dim=-1)
    on_face = ((points - lo).abs() < 1e-3) | ((points - hi).abs() < 1e-3)
    assert bool(inside.all()) and bool(on_face.any(dim=-1).all())


def test_camera_rays_have_unit_camera_z() -> None:
    pose = _camera(yaw=0.7, x=1.0, z=-2.0)
    k = intrinsics_from_fov(4, 6, math.radians(60.0))
    origins, directions = camera_rays(pose, k, 4, 6)
    forward = pose[0, :3, 2]
    torch.testing.assert_close(directions @ forward, torch.ones(1, 4, 6))
    torch.testing.assert_close(origins[0, 0, 0], pose[0, :3, 3])
