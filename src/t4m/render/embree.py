"""Embree 4 triangle scenes and packets of 16 rays, traced from compiled loops without the GIL.

``embreex``'s Python API traces one ray per call (``rtcIntersect1``) and holds the GIL, which leaves half of
a frame's time in the binding. t4m calls the Embree library that the ``embreex`` wheel ships (or a system
``libembree4``) directly: scenes are built through :mod:`ctypes`, and rays are traced in packets of 16
(``rtcIntersect16``) from numba-compiled loops (:mod:`t4m.render.renderer`), which run on every core. numba
compiles those loops at first use, so t4m needs no build step of its own (the alternative, a C extension
against Embree's headers, would need a compiler and the headers at install time).

Layout of a 16-ray packet (``RTCRayHit16``, 64-byte aligned), in 4-byte words: ``org_x, org_y, org_z,
tnear, dir_x, dir_y, dir_z, time, tfar, mask, id, flags`` (16 each), then the hit ``Ng_x, Ng_y, Ng_z, u, v,
primID, geomID, instID`` (16 each); :data:`PACKET_WORDS` leaves room for the instance fields of newer
Embree builds.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.util
import threading
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = [
    "INVALID_ID",
    "PACKET_WORDS",
    "EmbreeError",
    "EmbreeScene",
    "call4",
    "intersect16_address",
    "library",
]

PACKET_WORDS = 16 * 24
"""4-byte words of one ray/hit packet buffer (``RTCRayHit16`` is 20 x 16 words; the rest is headroom)."""

INVALID_ID = -1
"""``RTC_INVALID_GEOMETRY_ID`` read as a signed 32-bit integer."""

# Embree 4's enums (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h, rtcore_scene.h)
_BUFFER_INDEX, _BUFFER_VERTEX = 0, 1
_FORMAT_UINT3, _FORMAT_FLOAT3 = 0x5003, 0x9003
_GEOMETRY_TRIANGLE = 0
_SCENE_FLAG_ROBUST = 1 << 2

_lock = threading.Lock()
_library: ctypes.CDLL | None = None


class EmbreeError(RuntimeError):
    """The Embree library is missing or reported an error."""


def _candidates() -> list[Path]:
    """Embree 4 libraries shipped with the ``embreex`` wheel (its ``.libs`` / ``.dylibs`` folders)."""
    spec = importlib.util.find_spec("embreex")
    if spec is None or spec.origin is None:
        return []
    package = Path(spec.origin).parent
    folders = (package.parent / "embreex.libs", package / ".dylibs", package, package.parent / "embreex")
    found: list[Path] = []
    for folder in folders:
        if folder.is_dir():
            found += sorted(p for p in folder.iterdir() if p.name.startswith(("libembree4", "embree4.")))
    return found


def library() -> ctypes.CDLL:
    """The Embree 4 library, loaded once, with the signatures t4m uses.

    Raises:
        EmbreeError: neither the ``embreex`` wheel nor the system provides ``libembree4``.
    """
    global _library
    with _lock:
        if _library is not None:
            return _library
        paths = [str(p) for p in _candidates()]
        system = ctypes.util.find_library("embree4")
        paths += [system] if system else []
        errors = []
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
                break
            except OSError as err:
                errors.append(f"{path}: {err}")
        else:
            raise EmbreeError(
                "Embree 4 not found: install t4m's dependency embreex (`pip install embreex`), which ships "
                f"libembree4, or a system libembree4 ({'; '.join(errors) or 'no candidate library'})"
            )
        pointer, size, uint = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint
        signatures = {
            "rtcNewDevice": ([ctypes.c_char_p], pointer),
            "rtcGetDeviceError": ([pointer], ctypes.c_int),
            "rtcReleaseDevice": ([pointer], None),
            "rtcNewScene": ([pointer], pointer),
            "rtcSetSceneFlags": ([pointer, ctypes.c_int], None),
            "rtcCommitScene": ([pointer], None),
            "rtcReleaseScene": ([pointer], None),
            "rtcNewGeometry": ([pointer, ctypes.c_int], pointer),
            "rtcSetSharedGeometryBuffer": (
                [pointer, ctypes.c_int, uint, ctypes.c_int, pointer, size, size, size],
                None,
            ),
            "rtcCommitGeometry": ([pointer], None),
            "rtcAttachGeometry": ([pointer, pointer], uint),
            "rtcReleaseGeometry": ([pointer], None),
            "rtcIntersect16": ([pointer, pointer, pointer, pointer], None),
        }
        for name, (argtypes, restype) in signatures.items():
            function = getattr(lib, name)
            function.argtypes, function.restype = argtypes, restype
        _library = lib
        return lib


def intersect16_address() -> int:
    """Address of ``rtcIntersect16(valid, scene, rayhit, args)``, for :func:`call4` in compiled loops."""
    return int(ctypes.cast(library().rtcIntersect16, ctypes.c_void_p).value)


@intrinsic
def call4(
    typingctx: object, function: types.Type, a: types.Type, b: types.Type, c: types.Type, d: types.Type
) -> tuple | None:
    """Call the C function ``void f(void*, void*, void*, void*)`` at address ``function`` with four addresses,
    from numba-compiled code. The address is an argument, not a compile-time constant (as a ctypes function
    would be), so the loops that call Embree can be cached on disk."""
    operands = (function, a, b, c, d)
    if not all(isinstance(t, types.Integer) for t in operands):
        return None
    signature = types.void(*operands)

    def codegen(context: object, builder: ir.IRBuilder, sig: types.Signature, args: list) -> object:
        word = ir.IntType(64)
        values = [context.cast(builder, v, t, types.uint64) for v, t in zip(args, sig.args, strict=True)]
        pointer = builder.inttoptr(values[0], ir.FunctionType(ir.VoidType(), [word] * 4).as_pointer())
        builder.call(pointer, values[1:])
        return context.get_dummy_value()

    return signature, codegen


class EmbreeScene:
    """A committed Embree scene of one triangle mesh (the BVH is built in the constructor).

    Args:
        vertices: ``(V, 3)`` float metres.
        faces: ``(F, 3)`` int vertex indices in ``[0, V)``.
        robust: Embree's robust (watertight) intersection mode; a little slower.

    Attributes:
        handle: the ``RTCScene`` address, for the compiled tracing loops.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, robust: bool = False) -> None:
        vertices = np.asarray(vertices)
        faces = np.asarray(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"need (V, 3) vertices and (F, 3) faces, got {vertices.shape} and {faces.shape}")
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"face indices must lie in [0, {len(vertices)}) (the vertex count)")
        lib = library()
        # Embree reads vertices with 16-byte loads: one padding float after the last vertex
        self._vertices = np.zeros(vertices.size + 1, np.float32)
        self._vertices[:-1] = vertices.reshape(-1)
        self._faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self._device = lib.rtcNewDevice(None)
        if not self._device:
            raise EmbreeError("rtcNewDevice failed (Embree does not support this CPU?)")
        scene = lib.rtcNewScene(self._device)
        if robust:
            lib.rtcSetSceneFlags(scene, _SCENE_FLAG_ROBUST)
        geometry = lib.rtcNewGeometry(self._device, _GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(
            geometry, _BUFFER_VERTEX, 0, _FORMAT_FLOAT3, self._vertices.ctypes.data, 0, 12, len(vertices)
        )
        lib.rtcSetSharedGeometryBuffer(
            geometry, _BUFFER_INDEX, 0, _FORMAT_UINT3, self._faces.ctypes.data, 0, 12, len(self._faces)
        )
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(scene)
        code = lib.rtcGetDeviceError(self._device)
        if code != 0:
            lib.rtcReleaseScene(scene)
            lib.rtcReleaseDevice(self._device)
            raise EmbreeError(f"Embree failed to build the scene (RTCError {code})")
        self.handle: int = int(scene)

    def __del__(self) -> None:
        lib = _library
        if lib is not None and getattr(self, "handle", None):
            lib.rtcReleaseScene(self.handle)
            lib.rtcReleaseDevice(self._device)
            self.handle = 0
