"""Random-walk camera trajectories through the free space of a scene.

The agent moves like a Habitat agent: each frame follows one action, a forward step of ``step`` metres or a
turn of ``turn`` radians about the vertical axis, with the camera at ``CAMERA_HEIGHT`` above the floor and
level (no pitch or roll). It turns when the step ahead is blocked (or at random) and never stands within
``AGENT_RADIUS`` of furniture or walls. The walk starts looking at a piece of furniture so that the frames
see objects.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from t4m.constants import CAMERA_HEIGHT
from t4m.world.scene import Scene

__all__ = ["Trajectory", "look_around", "pose_from_yaw", "random_walk"]


class Trajectory(NamedTuple):
    """A walk of T frames.

    Attributes:
        positions: ``(T, 3)`` float32 camera centres in world metres.
        yaw: ``(T,)`` float32 heading in radians; the camera looks along ``(sin yaw, 0, cos yaw)``.
        pose: ``(T, 4, 4)`` float32 OpenCV camera-to-world matrices.
    """

    positions: torch.Tensor
    yaw: torch.Tensor
    pose: torch.Tensor


def pose_from_yaw(positions: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Camera-to-world matrices of level OpenCV cameras.

    Args:
        positions: ``(T, 3)`` camera centres in metres.
        yaw: ``(T,)`` headings in radians: optical axis ``(sin yaw, 0, cos yaw)``, image down = world -y.

    Returns:
        ``(T, 4, 4)`` float32 camera-to-world matrices; columns of the rotation are the camera's x (right),
        y (down) and z (forward) axes in world coordinates.
    """
    sin, cos = torch.sin(yaw), torch.cos(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    right = torch.stack([-cos, zero, sin], dim=-1)
    down = torch.stack([zero, -one, zero], dim=-1)
    forward = torch.stack([sin, zero, cos], dim=-1)
    pose = torch.zeros(yaw.shape[0], 4, 4, dtype=torch.float32)
    pose[:, :3, :3] = torch.stack([right, down, forward], dim=-1)
    pose[:, :3, 3] = positions
    pose[:, 3, 3] = 1.0
    return pose


def _start(scene: Scene, generator: torch.Generator) -> tuple[float, float, float]:
    """A walkable start ``(x, z, yaw)`` 1.2-3.5 m from a random object, looking at it."""
    rows, cols = torch.nonzero(scene.walkable, as_tuple=True)
    if rows.numel() == 0:
        raise ValueError("scene has no walkable cell; generate another scene")
    res = scene.grid_resolution
    xs = scene.grid_origin[0] + (cols.float() + 0.5) * res
    zs = scene.grid_origin[1] + (rows.float() + 0.5) * res
    for _ in range(8):
        if not scene.objects:
            break
        obj = scene.objects[int(torch.randint(0, len(scene.objects), (), generator=generator))]
        cx, cz = (obj.rect[0] + obj.rect[2]) / 2, (obj.rect[1] + obj.rect[3]) / 2
        room = scene.rooms[obj.room]
        distance = torch.hypot(xs - cx, zs - cz)
        in_room = (xs > room[0]) & (xs < room[2]) & (zs > room[1]) & (zs < room[3])
        candidates = torch.nonzero(in_room & (distance > 1.2) & (distance < 3.5))[:, 0]
        if candidates.numel() > 0:
            pick = candidates[int(torch.randint(0, candidates.numel(), (), generator=generator))]
            x, z = float(xs[pick]), float(zs[pick])
            jitter = math.radians(20.0) * (2.0 * float(torch.rand((), generator=generator)) - 1.0)
            return x, z, math.atan2(cx - x, cz - z) + jitter
    pick = int(torch.randint(0, xs.numel(), (), generator=generator))
    x, z = float(xs[pick]), float(zs[pick])
    room = scene.rooms[0]
    return x, z, math.atan2((room[0] + room[2]) / 2 - x, (room[1] + room[3]) / 2 - z)


def random_walk(
    scene: Scene,
    num_frames: int,
    generator: torch.Generator,
    step: float = 0.1,
    turn: float = math.radians(9.0),
    turn_prob: float = 0.25,
    height: float = CAMERA_HEIGHT,
) -> Trajectory:
    """Walk ``num_frames`` frames through the scene's free space.

    Frame 0 is the start; each later frame follows one action: with probability ``turn_prob``, or when the
    step ahead would leave the walkable space, a turn of ``turn`` radians (keeping its direction, flipping
    it with probability 0.2); otherwise a forward step of ``step`` metres.

    Args:
        scene: the scene to walk in.
        num_frames: number of frames T >= 1.
        generator: source of randomness.
        step: forward step in metres.
        turn: turn angle in radians.
        turn_prob: probability of a turn when the way ahead is free.
        height: camera height above the floor in metres.

    Returns:
        :class:`Trajectory` of T frames.
    """
    if num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    x, z, yaw = _start(scene, generator)
    direction = 1.0 if float(torch.rand((), generator=generator)) < 0.5 else -1.0
    positions, yaws = [(x, height, z)], [yaw]
    for _ in range(num_frames - 1):
        nx, nz = x + step * math.sin(yaw), z + step * math.cos(yaw)
        free = bool(scene.is_walkable(torch.tensor(nx), torch.tensor(nz)))
        if float(torch.rand((), generator=generator)) < turn_prob or not free:
            if float(torch.rand((), generator=generator)) < 0.2:
                direction = -direction
            yaw += direction * turn
        else:
            x, z = nx, nz
        positions.append((x, height, z))
        yaws.append(yaw)
    positions_t = torch.tensor(positions, dtype=torch.float32)
    yaw_t = torch.tensor(yaws, dtype=torch.float32)
    return Trajectory(positions=positions_t, yaw=yaw_t, pose=pose_from_yaw(positions_t, yaw_t))


def look_around(walk: Trajectory, views: int) -> Trajectory:
    """The frames of a walk that turns to ``views`` headings at each waypoint.

    Args:
        walk: T waypoints.
        views: headings per waypoint, ``2 pi / views`` apart, the waypoint's own heading first, then turning
            right (decreasing yaw), so that view k looks where a panorama at the waypoint has longitude
            ``2 pi k / views``.

    Returns:
        :class:`Trajectory` of ``T * views`` frames, waypoint-major; ``walk`` itself for ``views == 1``.
    """
    if views < 1:
        raise ValueError(f"views must be >= 1 frames per waypoint, got {views}")
    if views == 1:
        return walk
    turns = torch.arange(views, dtype=walk.yaw.dtype) * (2 * math.pi / views)
    yaw = (walk.yaw[:, None] - turns).reshape(-1)
    positions = walk.positions.repeat_interleave(views, dim=0)
    return Trajectory(positions=positions, yaw=yaw, pose=pose_from_yaw(positions, yaw))
