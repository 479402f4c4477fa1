"""Meshes to render: the appearance mesh (rgb, depth) and the semantic mesh (labels), in Habitat coordinates.

Habitat renders rgb and depth from a scene's textured mesh and the semantic sensor from a second mesh whose
faces carry object ids (Matterport3D's ``_semantic.ply``, Replica's ``mesh_semantic.ply``). A
:class:`MeshScene` holds both, plus the label of every object for the scene being built; when the two
meshes are the same triangles (t4m's exports), :func:`match_faces` hands the object ids to the appearance
mesh's faces and the renderer casts each ray once.

Files are z-up; :func:`habitat_from_file` applies Habitat's rotation ``(x, y, z) -> (x, z, -y)``
(docs/data.md, "Coordinate frames").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

__all__ = [
    "AppearanceMesh",
    "MeshFileError",
    "MeshScene",
    "SemanticMesh",
    "habitat_from_file",
    "load_appearance",
    "load_semantic_ply",
    "match_faces",
]

_DEFAULT_COLOUR = (255.0, 255.0, 255.0)
"""glTF's base colour of a material without one."""


class MeshFileError(ValueError):
    """A mesh file is missing, unreadable or lacks what the renderer needs; the message names the file."""


def habitat_from_file(points: np.ndarray) -> np.ndarray:
    """Habitat coordinates of z-up file coordinates: ``(x, y, z)_habitat = (x, z, -y)_file``.

    Args:
        points: ``(..., 3)`` metres, z-up.

    Returns:
        ``(..., 3)`` float32 metres, y-up.
    """
    points = np.asarray(points)
    return np.stack([points[..., 0], points[..., 2], -points[..., 1]], axis=-1).astype(np.float32)


@dataclass(frozen=True)
class AppearanceMesh:
    """The mesh rgb and depth come from, as flat arrays for vectorised shading.

    Attributes:
        vertices: ``(V, 3)`` float32 Habitat metres.
        faces: ``(F, 3)`` int32 vertex indices.
        face_texture: ``(F,)`` int32 texture of each face, -1 for colour-only faces.
        face_uv: ``(F, 3, 2)`` float32 texture coordinates of the corners (origin bottom-left, as trimesh).
        face_colour: ``(F, 3, 3)`` uint8 corner colours (vertex colours or the material's base colour; unused
            on textured faces).
        face_flat: ``(F,)`` bool, the three corner colours are equal (no interpolation needed).
        texels: ``(N,)`` uint32 all textures' texels, row-major, one texture after the other, each packed as
            the bytes R, G, B, 0 (one gather per texel).
        texture_offset: ``(K,)`` int64 first texel of every texture.
        texture_size: ``(K, 2)`` int64 ``(height, width)`` of every texture.
        texture_factor: ``(K, 3)`` float32 base-colour factor in [0, 1] multiplying each texture.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_texture: np.ndarray
    face_uv: np.ndarray
    face_colour: np.ndarray
    face_flat: np.ndarray
    texels: np.ndarray
    texture_offset: np.ndarray
    texture_size: np.ndarray
    texture_factor: np.ndarray

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])


@dataclass(frozen=True)
class SemanticMesh:
    """The mesh the semantic sensor sees.

    Attributes:
        vertices: ``(V, 3)`` float32 Habitat metres.
        faces: ``(F, 3)`` int32 vertex indices (polygons fanned into triangles).
        face_object: ``(F,)`` int64 object id of every face (-1: none).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray


@dataclass(frozen=True)
class MeshScene:
    """A scene to render: appearance, semantics and the t4m label of every object.

    Attributes:
        name: scene name (errors and progress).
        appearance: the rgb / depth mesh.
        semantic: the semantic mesh.
        object_label: ``(M,)`` int64 t4m label of object id ``0 .. M - 1`` (0 = void; ids beyond M are void).
        face_object: ``(F,)`` int64 object id of every appearance face when both meshes are the same
            triangles (:func:`match_faces`), else None (the renderer then casts against the semantic mesh).
    """

    name: str
    appearance: AppearanceMesh
    semantic: SemanticMesh
    object_label: np.ndarray
    face_object: np.ndarray | None = None


def _read(path: Path, what: str, scene: str, load: Callable[[], object]) -> object:
    if not path.is_file():
        raise MeshFileError(f"scene {scene}: {what} not found: {path}")
    try:
        return load()
    except Exception as err:
        raise MeshFileError(f"scene {scene}: cannot read {what} {path}: {type(err).__name__}: {err}") from err


def _image_of(material: object) -> object | None:
    for attribute in ("baseColorTexture", "image"):
        image = getattr(material, attribute, None)
        if image is not None:
            return image
    return None


def _base_colour(material: object, textured: bool) -> np.ndarray:
    """``(3,)`` float32 base colour of a trimesh material in [0, 255]: glTF's ``baseColorFactor`` (white when
    unset, glTF's default); for other materials without texture their main (diffuse) colour."""
    factor = getattr(material, "baseColorFactor", None)
    if factor is None and not textured and not isinstance(material, trimesh.visual.material.PBRMaterial):
        factor = getattr(material, "main_color", None)
    if factor is None:
        return np.asarray(_DEFAULT_COLOUR, np.float32)
    raw = np.asarray(factor)
    factor = raw.astype(np.float32)[:3]
    return factor * 255.0 if raw.dtype.kind == "f" and factor.max() <= 1.0 else factor


def load_appearance(path: str | Path, scene: str = "", rotate: bool = True) -> AppearanceMesh:
    """The textured mesh of a ``.glb`` (or any file trimesh reads): every node's geometry with its transform.

    Per geometry: a base-colour texture with texture coordinates (times the material's factor), else vertex
    or face colours, else the material's base colour.

    Args:
        path: the mesh file.
        scene: scene name for error messages.
        rotate: apply Habitat's z-up -> y-up rotation (:func:`habitat_from_file`).

    Raises:
        MeshFileError: missing, unreadable or empty file (naming the file and the scene).
    """
    path = Path(path)
    loaded = _read(path, "mesh", scene, lambda: trimesh.load(path, process=False))
    if isinstance(loaded, trimesh.Trimesh):
        parts = [(np.eye(4), loaded)]
    elif isinstance(loaded, trimesh.Scene):
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, name = loaded.graph[node]
            geometry = loaded.geometry[name]
            if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
                parts.append((transform, geometry))
    else:
        raise MeshFileError(f"scene {scene}: {path} holds no triangle mesh (got {type(loaded).__name__})")
    if not parts:
        raise MeshFileError(f"scene {scene}: {path} holds no triangles")
    return _pack_appearance(parts, rotate)


def _pack_appearance(parts: Sequence[tuple[np.ndarray, trimesh.Trimesh]], rotate: bool) -> AppearanceMesh:
    vertices, faces, texture, uv, colour = [], [], [], [], []
    images: dict[int, int] = {}
    texels, offsets, sizes, factors = [], [], [], []
    start, total = 0, 0
    for transform, mesh in parts:
        points = trimesh.transform_points(np.asarray(mesh.vertices, dtype=np.float64), transform)
        tri = np.asarray(mesh.faces, dtype=np.int64)
        count = len(tri)
        visual = mesh.visual
        image = _image_of(getattr(visual, "material", None)) if visual.kind == "texture" else None
        face_uv = np.zeros((count, 3, 2), np.float32)
        face_colour = np.zeros((count, 3, 3), np.uint8)
        face_texture = np.full(count, -1, np.int32)
        if image is not None and getattr(visual, "uv", None) is not None:
            key = id(image)
            if key not in images:
                array = np.asarray(image.convert("RGBA"), dtype=np.uint8).copy()
                array[..., 3] = 0
                images[key] = len(offsets)
                offsets.append(total)
                sizes.append(array.shape[:2])
                texels.append(array.reshape(-1, 4).view(np.uint32)[:, 0])
                factors.append(_base_colour(visual.material, textured=True) / 255.0)
                total += array.shape[0] * array.shape[1]
            face_texture[:] = images[key]
            face_uv = np.asarray(visual.uv, dtype=np.float32)[tri]
        elif visual.kind == "vertex":
            face_colour = np.asarray(visual.vertex_colors, dtype=np.uint8)[tri][..., :3]
        elif visual.kind == "face":
            face_colour[:] = np.asarray(visual.face_colors, dtype=np.uint8)[:, None, :3]
        else:
            face_colour[:] = np.rint(_base_colour(getattr(visual, "material", None), textured=False))
        vertices.append(points)
        faces.append(tri + start)
        texture.append(face_texture)
        uv.append(face_uv)
        colour.append(face_colour)
        start += len(points)
    points = np.concatenate(vertices)
    colours = np.concatenate(colour)
    return AppearanceMesh(
        vertices=habitat_from_file(points) if rotate else points.astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        face_texture=np.concatenate(texture),
        face_uv=np.concatenate(uv),
        face_colour=colours,
        face_flat=(colours == colours[:, :1]).all(axis=(1, 2)),
        texels=np.concatenate(texels) if texels else np.zeros(1, np.uint32),
        texture_offset=np.asarray(offsets, dtype=np.int64),
        texture_size=np.asarray(sizes, dtype=np.int64).reshape(-1, 2),
        texture_factor=np.asarray(factors, dtype=np.float32).reshape(-1, 3),
    )


def _polygons(faces: np.ndarray, path: Path, scene: str) -> tuple[np.ndarray, np.ndarray]:
    """Triangles ``(F, 3)`` fanned from PLY polygons and the polygon of each triangle."""
    field = faces["vertex_indices"]
    if field.dtype.names is None or len(field.dtype.names) != 2:
        raise MeshFileError(
            f"scene {scene}: {path}: faces of varying vertex counts are not supported (triangles or quads)"
        )
    polygons = np.asarray(field[field.dtype.names[1]], dtype=np.int64)
    if polygons.ndim != 2 or polygons.shape[1] < 3:
        raise MeshFileError(f"scene {scene}: {path}: faces need at least 3 vertices")
    k = polygons.shape[1]
    fan = np.stack([np.zeros(k - 2, np.int64), np.arange(1, k - 1), np.arange(2, k)], axis=1)  # (k - 2, 3)
    tri = polygons[:, fan].reshape(-1, 3)
    return tri, np.repeat(np.arange(len(polygons)), k - 2)


def load_semantic_ply(path: str | Path, scene: str = "", rotate: bool = True) -> SemanticMesh:
    """A semantic PLY: vertices ``x y z`` and faces ``vertex_indices`` + ``object_id`` (quads are fanned).

    Args:
        path: ``{house}_semantic.ply`` or Replica's ``habitat/mesh_semantic.ply``.
        scene: scene name for error messages.
        rotate: apply Habitat's z-up -> y-up rotation.

    Raises:
        MeshFileError: missing or unreadable file, no ``object_id``, indices out of range.
    """
    path = Path(path)
    loaded = _read(path, "semantic mesh", scene, lambda: trimesh.load(path, file_type="ply", process=False))
    raw = getattr(loaded, "metadata", {}).get("_ply_raw")
    if raw is None or "face" not in raw or "vertex" not in raw:
        raise MeshFileError(f"scene {scene}: {path} is not a PLY mesh with vertices and faces")
    vertex, face = raw["vertex"]["data"], raw["face"]["data"]
    if face.dtype.names is None or "object_id" not in face.dtype.names:
        names = list(face.dtype.names or ())
        raise MeshFileError(
            f"scene {scene}: {path} has no face property 'object_id' (its faces have {names})"
        )
    points = np.stack([vertex[axis] for axis in "xyz"], axis=-1).astype(np.float64)
    tri, polygon = _polygons(face, path, scene)
    if tri.size and (tri.min() < 0 or tri.max() >= len(points)):
        raise MeshFileError(f"scene {scene}: {path}: face indices outside the {len(points)} vertices")
    return SemanticMesh(
        vertices=habitat_from_file(points) if rotate else points.astype(np.float32),
        faces=tri.astype(np.int32),
        face_object=np.asarray(face["object_id"], dtype=np.int64)[polygon],
    )


def _face_keys(vertices: np.ndarray, faces: np.ndarray, quantum: float) -> np.ndarray:
    """``(F, 9)`` int64 key of every triangle: its corners on a ``quantum`` grid, sorted (winding-free)."""
    corners = np.round(vertices[faces].astype(np.float64) / quantum).astype(np.int64)  # (F, 3, 3)
    order = np.lexsort((corners[..., 2], corners[..., 1], corners[..., 0]), axis=-1)
    return np.take_along_axis(corners, order[..., None], axis=1).reshape(len(faces), 9)


def match_faces(
    appearance: AppearanceMesh, semantic: SemanticMesh, quantum: float = 1e-4
) -> np.ndarray | None:
    """Object ids for the appearance faces when both meshes are the same triangles, else None.

    Two triangles are the same when their corners agree on a ``quantum``-metre grid (any order). Every
    appearance face must find a semantic face, and triangles that appear twice must agree on their object.

    Returns:
        ``(F,)`` int64 object id of every appearance face, or None.
    """
    if appearance.num_faces != len(semantic.faces):
        return None
    keys_a = _face_keys(appearance.vertices, appearance.faces, quantum)
    keys_s = _face_keys(semantic.vertices, semantic.faces, quantum)
    unique, inverse = np.unique(np.concatenate([keys_s, keys_a]), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    of_s, of_a = inverse[: len(keys_s)], inverse[len(keys_s) :]
    found = np.zeros(len(unique), bool)
    found[of_s] = True
    if not found[of_a].all():
        return None
    objects = np.full(len(unique), -1, np.int64)
    objects[of_s] = semantic.face_object
    clash = np.zeros(len(unique), bool)
    clash[of_s] = objects[of_s] != semantic.face_object
    if clash.any():
        return None
    return objects[of_a]
