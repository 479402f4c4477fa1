"""Render posed pinhole cameras in a mesh scene with Embree: rgb, z-depth, per-pixel label and object id.

Rays follow t4m's camera convention (OpenCV, pixel centres at ``(u + 0.5, v + 0.5)``): the ray of pixel
``(u, v)`` is ``R @ ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`` from the camera centre, so the ray
parameter of a hit is its z-depth along the optical axis. Embree finds the nearest triangle of every ray:

- rgb: the base colour at the hit, no lighting (Habitat's flat shading): the texture read bilinearly (texel
  centres at half-integers, wrapping as glTF's default sampler) at the barycentric interpolation of the
  corners' texture coordinates, times the material's factor; faces without texture interpolate their corner
  colours;
- depth: the hit's z-depth in metres clipped to ``max_depth``, 0 where nothing is hit;
- object id: the semantic face hit at the pixel centre (the same ray cast against the semantic mesh, or the
  appearance face's own object when both meshes are the same triangles); label: the object's t4m label.

Tracing and shading run in numba-compiled loops (:mod:`t4m.render.embree`): 4 x 4-pixel tiles are traced as
packets of 16 rays and shaded at once, in parallel over bands of 4 image rows, on ``workers`` threads. The
loops are compiled at the first render of a process (a few seconds).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import NamedTuple

import numba
import numpy as np
import torch

from t4m.constants import HABITAT_MAX_DEPTH
from t4m.render.embree import INVALID_ID, PACKET_WORDS, EmbreeScene, call4, intersect16_address
from t4m.render.mesh import AppearanceMesh, MeshScene

__all__ = ["MeshRenderer", "RenderedFrames", "available_cores", "shade"]

# word offsets of the fields of a 16-ray packet (t4m.render.embree)
_ORG, _TNEAR, _DIR, _TIME, _TFAR, _MASK, _ID, _FLAGS = 0, 48, 64, 112, 128, 144, 160, 176
_HIT_U, _HIT_V, _PRIM, _GEOM = 240, 256, 272, 288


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


def _mesh_arrays(mesh: AppearanceMesh) -> tuple[np.ndarray, ...]:
    """The appearance mesh's shading arrays, in the order the compiled loops take them."""
    return (
        np.ascontiguousarray(mesh.face_texture, np.int32),
        np.ascontiguousarray(mesh.face_uv, np.float32),
        np.ascontiguousarray(mesh.face_colour, np.uint8),
        np.ascontiguousarray(mesh.face_flat, np.bool_),
        np.ascontiguousarray(mesh.texels, np.uint32),
        np.ascontiguousarray(mesh.texture_offset, np.int64),
        np.ascontiguousarray(mesh.texture_size, np.int64),
        np.ascontiguousarray(mesh.texture_factor, np.float32),
    )


# The helpers below are inlined into the loops (numba's inline="always"): scalars in and out, no array views
# per pixel, so the loops do arithmetic and memory accesses only.


@numba.njit(nogil=True, inline="always")
def _to_byte(value: np.float32) -> np.uint8:
    return np.uint8(min(max(np.rint(value), np.float32(0.0)), np.float32(255.0)))


@numba.njit(nogil=True, inline="always")
def _bilinear(
    texels: np.ndarray, top: int, bottom: int, c0: int, c1: int, fx: np.float32, fy: np.float32, channel: int
) -> np.float32:
    """One channel of the bilinear texel lookup (texels packed as the bytes R, G, B, 0)."""
    shift = np.uint32(8 * channel)
    t00 = np.float32((texels[top + c0] >> shift) & np.uint32(255))
    t01 = np.float32((texels[top + c1] >> shift) & np.uint32(255))
    t10 = np.float32((texels[bottom + c0] >> shift) & np.uint32(255))
    t11 = np.float32((texels[bottom + c1] >> shift) & np.uint32(255))
    upper = t00 + fx * (t01 - t00)
    lower = t10 + fx * (t11 - t10)
    return upper + fy * (lower - upper)


@numba.njit(nogil=True, inline="always")
def _blend(
    colour: np.ndarray, face: int, channel: int, b0: np.float32, b1: np.float32, b2: np.float32
) -> np.uint8:
    value = (
        np.float32(colour[face, 0, channel]) * b0
        + np.float32(colour[face, 1, channel]) * b1
        + np.float32(colour[face, 2, channel]) * b2
    )
    return _to_byte(value)


@numba.njit(nogil=True, inline="always")
def _shade_hit(
    face_texture: np.ndarray,
    face_uv: np.ndarray,
    face_colour: np.ndarray,
    face_flat: np.ndarray,
    texels: np.ndarray,
    offset: np.ndarray,
    size: np.ndarray,
    factor: np.ndarray,
    face: int,
    b1: np.float32,
    b2: np.float32,
) -> tuple[np.uint8, np.uint8, np.uint8]:
    """``(r, g, b)`` base colour of a hit of ``face`` at barycentrics ``(b1, b2)`` (module docstring); the
    arrays are :func:`_mesh_arrays`'s."""
    b0 = np.float32(1.0) - b1 - b2
    texture = face_texture[face]
    if texture >= 0:
        uv_x = face_uv[face, 0, 0] * b0 + face_uv[face, 1, 0] * b1 + face_uv[face, 2, 0] * b2
        uv_y = face_uv[face, 0, 1] * b0 + face_uv[face, 1, 1] * b1 + face_uv[face, 2, 1] * b2
        height, width = size[texture, 0], size[texture, 1]
        x = uv_x * np.float32(width) - np.float32(0.5)
        y = (np.float32(1.0) - uv_y) * np.float32(height) - np.float32(0.5)
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        c0, r0 = np.int64(x0), np.int64(y0)
        if not (0 <= c0 < width and 0 <= r0 < height):  # glTF's default sampler repeats
            c0, r0 = c0 % width, r0 % height
        c1 = 0 if c0 + 1 == width else c0 + 1
        r1 = 0 if r0 + 1 == height else r0 + 1
        top, bottom = offset[texture] + r0 * width, offset[texture] + r1 * width
        return (
            _to_byte(_bilinear(texels, top, bottom, c0, c1, fx, fy, 0) * factor[texture, 0]),
            _to_byte(_bilinear(texels, top, bottom, c0, c1, fx, fy, 1) * factor[texture, 1]),
            _to_byte(_bilinear(texels, top, bottom, c0, c1, fx, fy, 2) * factor[texture, 2]),
        )
    if face_flat[face]:
        return face_colour[face, 0, 0], face_colour[face, 0, 1], face_colour[face, 0, 2]
    return (
        _blend(face_colour, face, 0, b0, b1, b2),
        _blend(face_colour, face, 1, b0, b1, b2),
        _blend(face_colour, face, 2, b0, b1, b2),
    )


@numba.njit(nogil=True, cache=True)
def _shade_all(mesh: tuple, face: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    face_texture, face_uv, face_colour, face_flat, texels, offset, size, factor = mesh
    out = np.empty((len(face), 3), np.uint8)
    for i in range(len(face)):
        out[i, 0], out[i, 1], out[i, 2] = _shade_hit(
            face_texture, face_uv, face_colour, face_flat, texels, offset, size, factor, face[i], b1[i], b2[i]
        )
    return out


def shade(mesh: AppearanceMesh, face: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Base colour of hits (the renderer's own shading, for hits found elsewhere).

    Args:
        mesh: the appearance mesh.
        face: ``(n,)`` hit faces (>= 0).
        b1, b2: ``(n,)`` barycentric coordinates of the hits (weights of corners 1 and 2; corner 0 gets
            ``1 - b1 - b2``), as Embree reports them.

    Returns:
        ``(n, 3)`` uint8 rgb.
    """
    face = np.asarray(face, np.int64)
    if face.size and (face.min() < 0 or face.max() >= mesh.num_faces):
        raise ValueError(f"faces must lie in [0, {mesh.num_faces}), the mesh's face count")
    return _shade_all(_mesh_arrays(mesh), face, np.asarray(b1, np.float32), np.asarray(b2, np.float32))


@numba.njit(nogil=True, inline="always")
def _packet() -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """A 64-byte aligned valid mask and ray/hit packet: ``(valid, words as float32, words as int32,
    valid address, packet address)``."""
    raw = np.zeros(16 + 16 + PACKET_WORDS, np.int32)
    start = ((64 - raw.ctypes.data % 64) % 64) // 4
    words = raw[start + 16 : start + 16 + PACKET_WORDS]
    valid_at = raw.ctypes.data + 4 * start
    return raw[start : start + 16], words.view(np.float32), words, valid_at, valid_at + 64


@numba.njit(nogil=True, inline="always")
def _set_ray(floats: np.ndarray, ints: np.ndarray, lane: int, origin: tuple, direction: tuple) -> None:
    """Lane ``lane`` of a packet: the ray ``origin + t direction``, ``t`` in ``[0, inf)``, not yet hit."""
    for axis in range(3):
        floats[_ORG + 16 * axis + lane] = origin[axis]
        floats[_DIR + 16 * axis + lane] = direction[axis]
    floats[_TNEAR + lane] = 0.0
    floats[_TIME + lane] = 0.0
    floats[_TFAR + lane] = np.inf
    ints[_MASK + lane] = -1
    ints[_ID + lane] = 0
    ints[_FLAGS + lane] = 0
    ints[_GEOM + lane] = INVALID_ID


@numba.njit(nogil=True, inline="always")
def _rearm(floats: np.ndarray, ints: np.ndarray) -> None:
    """Reset a traced packet's hits for a second cast of the same rays."""
    for lane in range(16):
        floats[_TFAR + lane] = np.inf
        ints[_GEOM + lane] = INVALID_ID


_COHERENT = np.zeros(16, np.int32)
"""``RTCIntersectArguments`` for camera rays: ``RTC_RAY_QUERY_FLAG_COHERENT``, every feature, no context or
callbacks (the zeros; the array is longer than the struct of any Embree 4 build)."""
_COHERENT[:2] = (1, -1)


@numba.njit(nogil=True, inline="always")
def _label_of(object_label: np.ndarray, found: int) -> int:
    """t4m label of object id ``found``: 0 (void) for -1 and ids without a label."""
    return object_label[found] if 0 <= found < len(object_label) else 0


@numba.njit(parallel=True, nogil=True, cache=True)
def _trace(intersect: int, scene: int, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    count = len(origins)
    distance = np.empty(count, np.float32)
    for packet in numba.prange((count + 15) // 16):
        valid, floats, ints, valid_at, packet_at = _packet()
        for lane in range(16):
            ray = min(16 * packet + lane, count - 1)
            valid[lane] = -1 if 16 * packet + lane < count else 0
            origin = (origins[ray, 0], origins[ray, 1], origins[ray, 2])
            _set_ray(floats, ints, lane, origin, (directions[ray, 0], directions[ray, 1], directions[ray, 2]))
        call4(intersect, valid_at, scene, packet_at, 0)
        for lane in range(min(16, count - 16 * packet)):
            hit = ints[_GEOM + lane] != INVALID_ID
            distance[16 * packet + lane] = floats[_TFAR + lane] if hit else np.inf
    return distance


@numba.njit(parallel=True, nogil=True, cache=True)
def _render(
    intersect: int,
    scene: int,
    semantic: int,
    arguments: int,
    rotation: np.ndarray,
    centre: np.ndarray,
    ray_x: np.ndarray,
    ray_y: np.ndarray,
    max_depth: float,
    mesh: tuple,
    face_object: np.ndarray,
    object_label: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    objects: np.ndarray,
    label: np.ndarray,
) -> None:
    face_texture, face_uv, face_colour, face_flat, texels, offset, size, factor = mesh
    frames, height, width = depth.shape
    bands = (height + 3) // 4
    limit = np.float32(max_depth)
    for job in numba.prange(frames * bands):
        f, v0 = job // bands, 4 * (job % bands)
        valid, floats, ints, valid_at, packet_at = _packet()
        origin = (centre[f, 0], centre[f, 1], centre[f, 2])
        for u0 in range(0, width, 4):
            for lane in range(16):
                v, u = v0 + lane // 4, u0 + lane % 4
                valid[lane] = -1 if v < height and u < width else 0
                x, y = ray_x[min(u, width - 1)], ray_y[min(v, height - 1)]
                direction = (
                    x * rotation[f, 0, 0] + y * rotation[f, 0, 1] + rotation[f, 0, 2],
                    x * rotation[f, 1, 0] + y * rotation[f, 1, 1] + rotation[f, 1, 2],
                    x * rotation[f, 2, 0] + y * rotation[f, 2, 1] + rotation[f, 2, 2],
                )
                _set_ray(floats, ints, lane, origin, direction)
            call4(intersect, valid_at, scene, packet_at, arguments)
            for lane in range(16):
                v, u = v0 + lane // 4, u0 + lane % 4
                if v >= height or u >= width:
                    continue
                if ints[_GEOM + lane] == INVALID_ID:
                    depth[f, v, u] = 0.0
                    rgb[f, v, u, 0] = rgb[f, v, u, 1] = rgb[f, v, u, 2] = 0
                    objects[f, v, u] = -1
                    label[f, v, u] = 0
                    continue
                face = ints[_PRIM + lane]
                depth[f, v, u] = min(floats[_TFAR + lane], limit)
                b1, b2 = floats[_HIT_U + lane], floats[_HIT_V + lane]
                colour = _shade_hit(
                    face_texture, face_uv, face_colour, face_flat, texels, offset, size, factor, face, b1, b2
                )
                rgb[f, v, u, 0], rgb[f, v, u, 1], rgb[f, v, u, 2] = colour
                if semantic == 0:  # the appearance faces carry the objects
                    objects[f, v, u] = face_object[face]
                    label[f, v, u] = _label_of(object_label, face_object[face])
            if semantic != 0:  # the same rays against the semantic mesh
                _rearm(floats, ints)
                call4(intersect, valid_at, semantic, packet_at, arguments)
                for lane in range(16):
                    v, u = v0 + lane // 4, u0 + lane % 4
                    if v < height and u < width:
                        hit = ints[_GEOM + lane] != INVALID_ID
                        found = face_object[ints[_PRIM + lane]] if hit else -1
                        objects[f, v, u] = found
                        label[f, v, u] = _label_of(object_label, found)


class MeshRenderer:
    """Render a :class:`~t4m.render.mesh.MeshScene` from posed pinhole cameras (module docstring).

    Args:
        scene: what to render.
        workers: threads that trace and shade (default: every available core).
        robust: Embree's robust (watertight) intersection mode; a little slower.

    The renderer is reusable; its Embree scenes are built once, in the constructor.
    """

    def __init__(self, scene: MeshScene, workers: int | None = None, robust: bool = False) -> None:
        if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
            raise ValueError(f"workers must be a positive number of threads or None, got {workers!r}")
        self.scene = scene
        self.workers = min(int(workers or available_cores()), numba.config.NUMBA_NUM_THREADS)
        appearance = scene.appearance
        self._appearance = EmbreeScene(appearance.vertices, appearance.faces, robust)
        self._mesh = _mesh_arrays(appearance)
        if scene.face_object is not None:
            self._semantic = None
            self._face_object = np.asarray(scene.face_object, np.int64)
        else:
            self._semantic = EmbreeScene(scene.semantic.vertices, scene.semantic.faces, robust)
            self._face_object = np.asarray(scene.semantic.face_object, np.int64)
        self._label = np.ascontiguousarray(scene.object_label, dtype=np.int64)
        self._intersect = intersect16_address()

    @contextlib.contextmanager
    def _threads(self) -> Iterator[None]:
        """numba's loops run on :attr:`workers` threads inside the block (the caller's count after it)."""
        previous = numba.get_num_threads()
        numba.set_num_threads(self.workers)
        try:
            yield
        finally:
            numba.set_num_threads(previous)

    def distance(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """``(n,)`` float32 ray parameter of the nearest appearance-mesh hit (``inf`` where none).

        Args:
            origins: ``(n, 3)`` metres; directions: ``(n, 3)`` (unit length for metres).
        """
        origins = np.ascontiguousarray(origins, np.float32).reshape(-1, 3)
        directions = np.ascontiguousarray(directions, np.float32).reshape(-1, 3)
        if origins.shape != directions.shape:
            raise ValueError(f"origins {origins.shape} and directions {directions.shape} must match")
        with self._threads():
            return _trace(self._intersect, self._appearance.handle, origins, directions)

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
        rgb = np.empty((frames, height, width, 3), np.uint8)
        depth = np.empty((frames, height, width), np.float32)
        objects = np.empty((frames, height, width), np.int64)
        label = np.empty((frames, height, width), np.int64)
        # pixel centres' ray coordinates (x / z, y / z) in the camera frame
        ray_x = ((np.arange(width) + 0.5 - k[0, 2]) / k[0, 0]).astype(np.float32)
        ray_y = ((np.arange(height) + 0.5 - k[1, 2]) / k[1, 1]).astype(np.float32)
        with self._threads():
            _render(
                self._intersect,
                self._appearance.handle,
                self._semantic.handle if self._semantic is not None else 0,
                _COHERENT.ctypes.data,
                np.ascontiguousarray(pose_np[:, :3, :3], np.float32),
                np.ascontiguousarray(pose_np[:, :3, 3], np.float32),
                ray_x,
                ray_y,
                float(max_depth),
                self._mesh,
                self._face_object,
                self._label,
                rgb,
                depth,
                objects,
                label,
            )
        return RenderedFrames(
            rgb=torch.from_numpy(rgb),
            depth=torch.from_numpy(depth),
            label=torch.from_numpy(label),
            object_id=torch.from_numpy(objects),
        )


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
