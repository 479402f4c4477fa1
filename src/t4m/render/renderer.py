"""Render posed pinhole cameras in a mesh scene with Embree: rgb, z-depth, per-pixel label and object id.

Rays follow t4m's camera convention (OpenCV, pixel centres at ``(u + 0.5, v + 0.5)``): the ray of pixel
``(u, v)`` is ``R @ ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`` from the camera centre, so the ray
parameter of a hit is its z-depth along the optical axis. Embree (through ``embreex``) finds the nearest
triangle of every ray; everything around the queries is vectorised numpy:

- rgb: the base colour at the hit, no lighting (Habitat's flat shading): the texture read bilinearly (texel
  centres at half-integers, wrapping as glTF's default sampler) at the barycentric interpolation of the
  corners' texture coordinates, times the material's factor; faces without texture interpolate their corner
  colours;
- depth: the hit's z-depth in metres clipped to ``max_depth``, 0 where nothing is hit;
- object id: the semantic face hit at the pixel centre (the same ray cast against the semantic mesh, or the
  appearance face's own object when both meshes are the same triangles); label: the object's t4m label.

``embreex`` traces one ray at a time and holds the GIL, so all cores are used by forked worker processes
that share the committed Embree scenes copy-on-write and write their rows into one shared buffer (on systems
without ``fork`` the renderer runs in-process).
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.render.mesh import AppearanceMesh, MeshScene

__all__ = ["MeshRenderer", "RenderedFrames", "available_cores", "shade"]


class RenderedFrames(NamedTuple):
    """Rendered frames.

    Attributes:
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` float32 z-depth in metres, 0 where nothing is hit, at most ``max_depth``.
        label: ``(T, H, W)`` int64 t4m label of the semantic face hit (0 = void, also where nothing is hit).
        object_id: ``(T, H, W)`` int64 object id of the semantic face hit, -1 where none.
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    label: torch.Tensor
    object_id: torch.Tensor


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _embree(vertices: np.ndarray, faces: np.ndarray, robust: bool) -> rtcore_scene.EmbreeScene:
    scene = rtcore_scene.EmbreeScene(robust=robust)
    TriangleMesh(scene, np.ascontiguousarray(vertices, np.float32), np.ascontiguousarray(faces, np.int32))
    probe = np.zeros((1, 3), np.float32)
    scene.run(probe, probe + np.float32([0, 0, 1]))  # commits the scene (builds the BVH) before any fork
    return scene


def _texels(mesh: AppearanceMesh, index: np.ndarray) -> np.ndarray:
    """``(n, 3)`` float32 texels at flat indices (one 4-byte gather each)."""
    return mesh.texels.take(index).view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)


def _bilinear(mesh: AppearanceMesh, texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``(n, 3)`` float32 colour in [0, 255] of textures ``texture`` ``(n,)`` at ``uv`` ``(n, 2)`` float32."""
    height = mesh.texture_size[:, 0].take(texture)
    width = mesh.texture_size[:, 1].take(texture)
    x = uv[:, 0] * width.astype(np.float32) - np.float32(0.5)
    y = (np.float32(1.0) - uv[:, 1]) * height.astype(np.float32) - np.float32(0.5)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    c0 = np.remainder(x0.astype(np.int64), width)  # glTF's default sampler repeats
    r0 = np.remainder(y0.astype(np.int64), height)
    c1 = c0 + 1
    c1[c1 == width] = 0
    r1 = r0 + 1
    r1[r1 == height] = 0
    offset = mesh.texture_offset.take(texture)
    top, bottom = offset + r0 * width, offset + r1 * width
    t00, t01 = _texels(mesh, top + c0), _texels(mesh, top + c1)
    t10, t11 = _texels(mesh, bottom + c0), _texels(mesh, bottom + c1)
    upper = t00 + fx * (t01 - t00)
    lower = t10 + fx * (t11 - t10)
    return (upper + fy * (lower - upper)) * np.take(mesh.texture_factor, texture, axis=0)


def _interpolate(corners: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """``(n, c)`` float32 barycentric interpolation of corner values ``(n, 3, c)``."""
    weight = np.stack([1.0 - b1 - b2, b1, b2], axis=1).astype(np.float32)
    return np.einsum("nkc,nk->nc", corners, weight)


def shade(mesh: AppearanceMesh, face: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Base colour of hits.

    Args:
        mesh: the appearance mesh.
        face: ``(n,)`` hit faces (>= 0).
        b1, b2: ``(n,)`` barycentric coordinates of the hits (weights of corners 1 and 2; corner 0 gets
            ``1 - b1 - b2``), as Embree reports them.

    Returns:
        ``(n, 3)`` uint8 rgb.
    """
    corners = np.take(mesh.face_colour, face, axis=0)  # (n, 3, 3) uint8
    out = np.ascontiguousarray(corners[:, 0])  # faces of one colour need no interpolation
    texture = mesh.face_texture.take(face)
    textured = np.flatnonzero(texture >= 0)
    if textured.size:
        uv = _interpolate(np.take(mesh.face_uv, face[textured], axis=0), b1[textured], b2[textured])
        colour = _bilinear(mesh, texture[textured], uv)
        out[textured] = np.clip(np.rint(colour), 0, 255).astype(np.uint8)
    blended = np.flatnonzero((texture < 0) & ~mesh.face_flat.take(face))
    if blended.size:
        colour = _interpolate(corners[blended].astype(np.float32), b1[blended], b2[blended])
        out[blended] = np.clip(np.rint(colour), 0, 255).astype(np.uint8)
    return out


class MeshRenderer:
    """Render a :class:`~t4m.render.mesh.MeshScene` from posed pinhole cameras (module docstring).

    Args:
        scene: what to render.
        workers: processes that trace rays (default: every available core; 1 renders in-process).
        rows_per_task: image rows traced together (the unit of work shared among the processes).
        robust: Embree's robust (watertight) intersection mode; a little slower.

    The renderer is reusable; its Embree scenes are built once, in the constructor.
    """

    def __init__(
        self, scene: MeshScene, workers: int | None = None, rows_per_task: int = 24, robust: bool = False
    ) -> None:
        if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
            raise ValueError(f"workers must be a positive number of processes or None, got {workers!r}")
        self.scene = scene
        self.workers = int(workers) if workers is not None else available_cores()
        if "fork" not in multiprocessing.get_all_start_methods():
            self.workers = 1
        self.rows_per_task = int(rows_per_task)
        appearance = scene.appearance
        self._appearance = _embree(appearance.vertices, appearance.faces, robust)
        if scene.face_object is not None:
            self._semantic = None
            self._face_object = scene.face_object
        else:
            self._semantic = _embree(scene.semantic.vertices, scene.semantic.faces, robust)
            self._face_object = scene.semantic.face_object
        labels = np.asarray(scene.object_label, dtype=np.int64)
        self._label = np.concatenate([labels, [0]])  # index -1 (no object) and unknown ids -> void

    def distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """``(n,)`` float32 ray parameter of the nearest appearance-mesh hit (``inf`` where none), in-process.

        Args:
            origins: ``(n, 3)`` metres; directions: ``(n, 3)`` (unit length for metres).
        """
        hit = self._appearance.run(
            np.ascontiguousarray(origins, np.float32), np.ascontiguousarray(directions, np.float32), output=1
        )
        return np.where(hit["primID"] >= 0, hit["tfar"], np.inf).astype(np.float32)

    def render(
        self,
        pose: torch.Tensor,
        intrinsics: torch.Tensor,
        height: int,
        width: int,
        max_depth: float = HABITAT_MAX_DEPTH,
    ) -> RenderedFrames:
        """Render T cameras.

        Args:
            pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices (metres).
            intrinsics: ``(3, 3)`` pinhole matrix in pixels (any fx, fy, cx, cy).
            height: image height H in pixels.
            width: image width W in pixels.
            max_depth: depth clip in metres (Habitat's 10 m).

        Returns:
            :class:`RenderedFrames` on the CPU.
        """
        pose_np, k = _check_inputs(pose, intrinsics, height, width)
        frames = pose_np.shape[0]
        layout = _Buffers(frames, height, width)
        tasks = [
            (f, v, min(v + self.rows_per_task, height))
            for f in range(frames)
            for v in range(0, height, self.rows_per_task)
        ]
        args = (pose_np, k, width, float(max_depth), layout)
        share = max(1, min(self.workers, len(tasks)))
        if share == 1:
            self._trace(tasks, *args)
        else:
            context = multiprocessing.get_context("fork")
            children = [
                context.Process(target=self._trace, args=(tasks[w::share], *args)) for w in range(1, share)
            ]
            for child in children:
                child.start()
            try:
                self._trace(tasks[0::share], *args)
            finally:
                for child in children:
                    child.join()
            failed = [child.exitcode for child in children if child.exitcode != 0]
            if failed:
                raise RuntimeError(
                    f"render worker processes failed (exit codes {failed}); see their errors above"
                )
        rgb, depth, objects = layout.arrays()
        label = self._label[np.where((objects >= 0) & (objects < len(self._label) - 1), objects, -1)]
        return RenderedFrames(
            rgb=torch.from_numpy(rgb.copy()),
            depth=torch.from_numpy(depth.copy()),
            label=torch.from_numpy(label),
            object_id=torch.from_numpy(objects.astype(np.int64)),
        )

    def _trace(
        self,
        tasks: Sequence[tuple[int, int, int]],
        pose: np.ndarray,
        k: np.ndarray,
        width: int,
        max_depth: float,
        layout: _Buffers,
    ) -> None:
        """Trace and shade the row blocks ``(frame, v0, v1)`` into the shared buffers."""
        rgb_out, depth_out, object_out = layout.arrays()
        u = ((np.arange(width) + 0.5 - k[0, 2]) / k[0, 0]).astype(np.float32)
        for f, v0, v1 in tasks:
            v = ((np.arange(v0, v1) + 0.5 - k[1, 2]) / k[1, 1]).astype(np.float32)
            rotation, centre = pose[f, :3, :3].astype(np.float32), pose[f, :3, 3].astype(np.float32)
            # rotation @ (u, v, 1) without a matrix product (no BLAS threads in a forked worker)
            directions = np.tile(u, len(v))[:, None] * rotation[:, 0]
            directions += np.repeat(v, width)[:, None] * rotation[:, 1]
            directions += rotation[:, 2]
            origins = np.broadcast_to(centre, directions.shape)
            hit = self._appearance.run(origins, directions, output=1)
            face = hit["primID"]
            found = face >= 0
            index = np.flatnonzero(found)
            # write straight into this block's rows of the shared buffers
            depth = depth_out[f, v0:v1].reshape(-1)
            np.minimum(hit["tfar"], np.float32(max_depth), out=depth)
            depth[~found] = 0.0
            rgb = rgb_out[f, v0:v1].reshape(-1, 3)
            rgb[~found] = 0
            rgb[index] = shade(self.scene.appearance, face[index], hit["u"][index], hit["v"][index])
            if self._semantic is not None:
                face = self._semantic.run(origins, directions)
            objects = object_out[f, v0:v1].reshape(-1)
            objects[:] = self._face_object.take(np.maximum(face, 0))
            objects[face < 0] = -1


class _Buffers:
    """rgb, depth and object-id arrays of T frames in one anonymous shared mapping (forked workers write
    into it, the parent reads it)."""

    def __init__(self, frames: int, height: int, width: int) -> None:
        self.shape = (frames, height, width)
        pixels = frames * height * width
        self.sizes = (pixels * 3, pixels * 4, pixels * 4)
        self.memory = mmap.mmap(-1, max(1, sum(self.sizes)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rgb_size, depth_size, _ = self.sizes
        rgb = np.frombuffer(self.memory, np.uint8, rgb_size, 0).reshape(*self.shape, 3)
        depth = np.frombuffer(self.memory, np.float32, depth_size // 4, rgb_size).reshape(self.shape)
        objects = np.frombuffer(self.memory, np.int32, depth_size // 4, rgb_size + depth_size).reshape(
            self.shape
        )
        return rgb, depth, objects


def _check_inputs(
    pose: torch.Tensor, intrinsics: torch.Tensor, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(pose, torch.Tensor) or pose.ndim != 3 or tuple(pose.shape[-2:]) != (4, 4):
        shape = tuple(pose.shape) if isinstance(pose, torch.Tensor) else type(pose).__name__
        raise ValueError(f"pose must be a (T, 4, 4) tensor of camera-to-world matrices, got {shape}")
    if not isinstance(intrinsics, torch.Tensor) or tuple(intrinsics.shape) != (3, 3):
        raise ValueError("intrinsics must be a (3, 3) tensor of pixels")
    for value, name in ((height, "height"), (width, "width")):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive number of pixels, got {value!r}")
    pose_np = pose.detach().cpu().double().numpy()
    k = intrinsics.detach().cpu().double().numpy()
    if not (np.isfinite(pose_np).all() and np.isfinite(k).all()):
        raise ValueError("pose and intrinsics must be finite (NaN or inf found)")
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f"intrinsics need positive focal lengths fx, fy, got {k[0, 0]}, {k[1, 1]}")
    return pose_np, k
