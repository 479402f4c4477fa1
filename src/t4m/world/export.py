"""Export generated scenes as the mesh files users have: Matterport3D's and Replica's Habitat releases.

So that the mesh pipeline (:mod:`t4m.render`, ``t4m-data build-mp3d`` / ``build-replica`` / ``gt-maps``) is
tested on files that t4m writes with independent code, not on its own data structures
(docs/data.md, "Inputs for building the layout from meshes"):

- Matterport3D, one folder per house ``{house}/``: ``{house}.glb`` (z-up; box faces with a procedural
  texture baked into base-colour atlas pages of ``texel`` metres per texel, one glTF material per page;
  ``plain`` materials as vertex colours, a mesh without texture), ``{house}_semantic.ply`` (binary, z-up,
  the same triangles with a face property ``object_id``) and ``{house}.house`` (``ASCII 1.1``: ``H``, one
  ``L`` per level, one ``R`` per room, the ``C`` categories and one ``O`` per object). The levels of a
  house are generated scenes stacked :data:`LEVEL_RISE` metres apart.
- Replica, one folder per scene ``{scene}/``: ``mesh.ply`` (quads, vertex colours: the texture at the
  vertices), ``habitat/mesh_semantic.ply`` (quads with ``object_id``), ``habitat/info_semantic.json``.
- Beside them the files of SMNet's repositories: ``paths.json`` (a tour per scene: agent positions on
  the floor and rotations ``x, y, z, w`` in Habitat coordinates), ``houses_dim.json`` (each scene's
  ``center`` and ``sizes``, Habitat coordinates) and, for Matterport3D, ``envs_splits.json``.

Objects: the boxes of one placed piece of furniture with one label form an object (category by label,
:data:`MP3D_CATEGORIES`: ``chest_of_drawers`` under mpcat40 ``furniture`` and ``sink`` under
``appliances`` exercise SMNet's raw-name rule); every structure box (floor, wall, ceiling, door, window,
picture) is an object of its own; rugs have no category (-1). Files are z-up: ``(x, y, z)_file =
(x, -z, y)_habitat``, the inverse of Habitat's rotation.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import trimesh
from PIL import Image

from t4m.constants import CAMERA_HEIGHT, CLASS_NAMES
from t4m.geometry import camera_to_world_to_habitat
from t4m.world.build import SPLIT_SCENE_OFFSETS, scene_generator
from t4m.world.materials import TEXTURES, shade_texture
from t4m.world.scene import Scene, generate_scene
from t4m.world.trajectory import random_walk

__all__ = [
    "LEVEL_RISE",
    "MP3D_CATEGORIES",
    "REPLICA_CLASSES",
    "ExportedScene",
    "SceneMesh",
    "export_matterport",
    "export_replica",
    "scene_objects",
    "tessellate",
]

LEVEL_RISE = 4.0
"""Metres between the floors of stacked levels."""
TOUR_STEP, TOUR_TURN = 0.25, math.radians(10.0)
"""Habitat's default action sizes, used for the exported tours."""
_PLAIN = TEXTURES.index("plain")
_S_AXIS = np.array([[2, 1, 2], [0, 0, 2], [0, 1, 0]])
_T_AXIS = np.array([[1, 2, 1], [2, 2, 0], [1, 0, 1]])
"""Surface axes ``[normal_axis, grain_axis]`` of a box face, as :mod:`t4m.world.raycast` textures them."""

MP3D_CATEGORIES: dict[str, tuple[str, int, str]] = {
    "shelving": ("bookshelf", 31, "shelving"),
    "chest_of_drawers": ("chest_of_drawers", 36, "furniture"),
    "bed": ("bed", 11, "bed"),
    "cushion": ("pillow", 8, "cushion"),
    "fireplace": ("fireplace", 27, "fireplace"),
    "sofa": ("sofa", 10, "sofa"),
    "table": ("dining table", 5, "table"),
    "chair": ("chair", 3, "chair"),
    "cabinet": ("kitchen cabinet", 7, "cabinet"),
    "plant": ("plant", 14, "plant"),
    "counter": ("kitchen counter", 26, "counter"),
    "sink": ("sink", 37, "appliances"),
    "wall": ("wall", 1, "wall"),
    "floor": ("floor", 2, "floor"),
    "ceiling": ("ceiling", 17, "ceiling"),
    "fixture": ("picture", 6, "picture"),
    "decoration": ("decoration", 39, "objects"),
}
"""``.house`` category (raw name, mpcat40 index, mpcat40 name) of each kind of exported object."""
REPLICA_CLASSES: dict[str, str] = {
    "shelving": "shelf",
    "chest_of_drawers": "rack",
    "bed": "comforter",
    "cushion": "pillow",
    "fireplace": "fireplace",
    "sofa": "sofa",
    "table": "desk",
    "chair": "chair",
    "cabinet": "base-cabinet",
    "plant": "indoor-plant",
    "counter": "countertop",
    "sink": "sink",
    "wall": "wall",
    "floor": "floor",
    "ceiling": "ceiling",
    "fixture": "picture",
    "decoration": "objects",
    "rug": "rug",
}
"""Replica ``class_name`` of each kind of exported object (fireplace is not in SMNet's Replica mapping)."""


@dataclass(frozen=True)
class SceneMesh:
    """The boxes of a scene as triangles (Habitat coordinates), with what texturing needs.

    Attributes:
        vertices: ``(V, 3)`` float32 metres, y-up.
        faces: ``(F, 3)`` int64 vertex indices, counter-clockwise seen from outside the box.
        face_box: ``(F,)`` int64 box of each triangle.
        vertex_st: ``(V, 2)`` float32 surface coordinates (metres) of each vertex on its box face.
        vertex_quad: ``(V,)`` int64 box face of each vertex.
        quad_box: ``(Q,)`` int64 box of each box face; ``quad_axis`` ``(Q,)`` its normal axis;
            ``quad_extent`` ``(Q, 2)`` float32 its size along s and t, metres.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_box: np.ndarray
    vertex_st: np.ndarray
    vertex_quad: np.ndarray
    quad_box: np.ndarray
    quad_axis: np.ndarray
    quad_extent: np.ndarray


@dataclass(frozen=True)
class ExportedScene:
    """One exported scene (a level of a Matterport3D house, or a Replica scene).

    Attributes:
        env: scene name (``{house}_{level}`` or the Replica scene).
        scene: the scene as placed in the file (levels raised by ``level * LEVEL_RISE``).
        box_object: ``(N,)`` int64 object id (the semantic mesh's ``object_id``) of every box.
        tour: ``(T, 4, 4)`` float32 OpenCV camera-to-world poses of the exported tour.
    """

    env: str
    scene: Scene
    box_object: np.ndarray
    tour: torch.Tensor


def _to_file(points: np.ndarray) -> np.ndarray:
    """Habitat ``(x, y, z)`` -> z-up file ``(x, -z, y)``."""
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


def tessellate(scene: Scene, max_edge: float | None = None) -> SceneMesh:
    """Triangles of every box face, each face split into a grid of cells at most ``max_edge`` metres wide.

    Args:
        scene: the scene.
        max_edge: longest cell side in metres (None: two triangles per face). Large meshes for benchmarks.

    Returns:
        A :class:`SceneMesh`; faces of zero area are left out.
    """
    lo, hi = scene.lo.double().numpy(), scene.hi.double().numpy()
    grain = scene.grain.numpy()
    vertices, st, vquad, faces, fbox = [], [], [], [], []
    quad_box, quad_axis, quad_extent = [], [], []
    count = 0
    for box in range(scene.num_boxes):
        size = hi[box] - lo[box]
        for axis in range(3):
            s_axis, t_axis = _S_AXIS[axis, grain[box]], _T_AXIS[axis, grain[box]]
            ext_s, ext_t = size[s_axis], size[t_axis]
            if ext_s <= 0 or ext_t <= 0:
                continue
            nu = 1 if max_edge is None else max(1, math.ceil(ext_s / max_edge))
            nv = 1 if max_edge is None else max(1, math.ceil(ext_t / max_edge))
            s, t = np.meshgrid(
                np.linspace(0.0, ext_s, nu + 1), np.linspace(0.0, ext_t, nv + 1), indexing="ij"
            )
            s, t = s.reshape(-1), t.reshape(-1)
            corner = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
            a, b = corner[:-1, :-1].reshape(-1), corner[1:, :-1].reshape(-1)
            c, d = corner[1:, 1:].reshape(-1), corner[:-1, 1:].reshape(-1)
            # (s, t) -> (a, b, c) turns about e_s x e_t; flip where that is not the outward normal
            handed = np.cross(np.eye(3)[s_axis], np.eye(3)[t_axis])[axis]
            for side, outward in ((0, -1.0), (1, 1.0)):
                points = np.repeat(lo[box][None], s.size, axis=0)
                points[:, s_axis] += s
                points[:, t_axis] += t
                points[:, axis] = (lo, hi)[side][box][axis]
                quad = np.stack([a, b, c, d], 1) if handed * outward > 0 else np.stack([d, c, b, a], 1)
                tri = quad[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)  # pairs (q0, q1, q2), (q0, q2, q3)
                vertices.append(points)
                st.append(np.stack([s, t], 1))
                vquad.append(np.full(s.size, len(quad_box)))
                faces.append(tri + count)
                fbox.append(np.full(len(tri), box))
                quad_box.append(box)
                quad_axis.append(axis)
                quad_extent.append((ext_s, ext_t))
                count += s.size
    return SceneMesh(
        vertices=np.concatenate(vertices).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int64),
        face_box=np.concatenate(fbox).astype(np.int64),
        vertex_st=np.concatenate(st).astype(np.float32),
        vertex_quad=np.concatenate(vquad).astype(np.int64),
        quad_box=np.asarray(quad_box, dtype=np.int64),
        quad_axis=np.asarray(quad_axis, dtype=np.int64),
        quad_extent=np.asarray(quad_extent, dtype=np.float32),
    )


def _albedo(scene: Scene, box: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(M, 3)`` uint8 texture colour of surface points ``(s, t)`` (metres) of boxes ``box``."""
    b = torch.from_numpy(box)
    colour = shade_texture(
        scene.kind[b],
        torch.from_numpy(s.astype(np.float32)),
        torch.from_numpy(t.astype(np.float32)),
        scene.colour_a[b],
        scene.colour_b[b],
        scene.scale[b],
        scene.seed[b],
    )
    return (colour * 255.0).round().to(torch.uint8).numpy()


def _pack(sizes: np.ndarray, page: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Shelf-pack rectangles ``(Q, 2)`` (w, h) texels into square pages of side ``page``.

    Returns:
        page index ``(Q,)``, top-left corner ``(Q, 2)`` (x, y) texels, and the used height of every page.
    """
    order = np.argsort(-sizes[:, 1], kind="stable")
    where = np.zeros(len(sizes), dtype=np.int64)
    corner = np.zeros((len(sizes), 2), dtype=np.int64)
    heights = [0]
    x = y = shelf = 0
    for q in order:
        w, h = (int(v) for v in sizes[q])
        if w > page or h > page:
            raise ValueError(f"a face of {w}x{h} texels does not fit a {page}-texel page; raise texel")
        if x + w > page:
            x, y, shelf = 0, y + shelf, 0
        if y + h > page:
            heights.append(0)
            x = y = shelf = 0
        where[q], corner[q] = len(heights) - 1, (x, y)
        x, shelf = x + w, max(shelf, h)
        heights[-1] = max(heights[-1], y + h)
    return where, corner, heights


def _textured_meshes(
    scene: Scene, mesh: SceneMesh, texel: float, page: int
) -> tuple[list[trimesh.Trimesh], np.ndarray]:
    """glTF meshes of the scene: one per atlas page of textured faces, one of vertex-coloured faces.

    Returns:
        the meshes (z-up) and the mesh-order permutation of ``mesh.faces`` (which triangle comes where).
    """
    plain_face = scene.kind.numpy()[mesh.face_box] == _PLAIN
    out, order = [], []
    # vertex-coloured faces: the material's main colour, exactly, at every vertex
    plain = np.flatnonzero(plain_face)
    if plain.size:
        used, tri = np.unique(mesh.faces[plain], return_inverse=True)
        colour = (scene.colour_a.numpy()[mesh.face_box[plain]] * 255.0).round().astype(np.uint8)
        vertex_colour = np.zeros((used.size, 4), np.uint8)
        vertex_colour[tri.reshape(-1), :3] = np.repeat(colour, 3, axis=0)
        vertex_colour[:, 3] = 255
        out.append(
            trimesh.Trimesh(
                _to_file(mesh.vertices[used]), tri.reshape(-1, 3), vertex_colors=vertex_colour, process=False
            )
        )
        order.append(plain)
    textured = np.flatnonzero(~plain_face)
    if textured.size:
        quads = np.unique(mesh.vertex_quad[mesh.faces[textured, 0]])
        sizes = np.ceil(mesh.quad_extent[quads] / texel).astype(np.int64) + 2  # one texel of gutter around
        where, corner, heights = _pack(sizes, page)
        page_of, xy = np.full(len(mesh.quad_box), -1), np.zeros((len(mesh.quad_box), 2), np.int64)
        page_of[quads], xy[quads] = where, corner
        for index, height in enumerate(heights):
            in_page = quads[where == index]
            image = _bake(scene, mesh, in_page, sizes[where == index], xy[in_page], texel, (height, page))
            faces = textured[page_of[mesh.vertex_quad[mesh.faces[textured, 0]]] == index]
            used, tri = np.unique(mesh.faces[faces], return_inverse=True)
            quad = mesh.vertex_quad[used]
            texel_xy = xy[quad] + 1 + mesh.vertex_st[used] / texel  # continuous texel coordinates
            uv = np.stack([texel_xy[:, 0] / page, 1.0 - texel_xy[:, 1] / height], axis=1)
            material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(image))
            visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
            out.append(
                trimesh.Trimesh(
                    _to_file(mesh.vertices[used]), tri.reshape(-1, 3), visual=visual, process=False
                )
            )
            order.append(faces)
    return out, np.concatenate(order)


def _bake(
    scene: Scene,
    mesh: SceneMesh,
    quads: np.ndarray,
    sizes: np.ndarray,
    corners: np.ndarray,
    texel: float,
    shape: tuple[int, int],
    chunk: int = 1 << 20,
) -> np.ndarray:
    """One atlas page ``(H, W, 3)`` uint8: texel ``(i, j)`` of a face's rectangle holds the texture at
    ``s = (i - 0.5) * texel``, ``t = (j - 0.5) * texel`` (one texel of gutter before the face's origin)."""
    image = np.zeros((*shape, 3), dtype=np.uint8)
    counts = sizes[:, 0] * sizes[:, 1]
    starts = np.concatenate([[0], np.cumsum(counts)])
    for begin in range(0, int(starts[-1]), chunk):
        k = np.arange(begin, min(begin + chunk, int(starts[-1])))
        rect = np.searchsorted(starts, k, side="right") - 1
        local = k - starts[rect]
        i, j = local % sizes[rect, 0], local // sizes[rect, 0]
        colour = _albedo(scene, mesh.quad_box[quads[rect]], (i - 0.5) * texel, (j - 0.5) * texel)
        image[corners[rect, 1] + j, corners[rect, 0] + i] = colour
    return image


def _object_kind(scene: Scene, box: int) -> str:
    """What a box of the scene is, as an exported object: its label's name, or a structure kind."""
    label = int(scene.label[box])
    if label > 0:
        return CLASS_NAMES[label]
    if int(scene.object_id[box]) >= 0:
        return "decoration"  # a void part of a piece of furniture
    lo, hi = scene.lo[box], scene.hi[box]
    if bool(scene.ceiling[box]):
        return "ceiling"
    if float(hi[1]) <= 1e-6:
        return "floor"
    if float(hi[1]) >= scene.height - 1e-3:
        return "wall"
    return "rug" if float(hi[1] - lo[1]) < 0.02 else "fixture"


def scene_objects(scene: Scene) -> tuple[np.ndarray, list[str], list[int]]:
    """The semantic objects of a scene: the boxes of one placed piece of furniture with one label, and every
    structure box on its own.

    Returns:
        ``(N,)`` int64 object of every box (0-based, in order of first box), each object's kind (a label name,
        or ``floor``, ``wall``, ``ceiling``, ``fixture``, ``rug``, ``decoration``) and its room index.
    """
    keys: dict[tuple[int, int], int] = {}
    box_object = np.zeros(scene.num_boxes, dtype=np.int64)
    kinds, rooms = [], []
    for box in range(scene.num_boxes):
        owner = int(scene.object_id[box])
        key = (owner, int(scene.label[box])) if owner >= 0 else (-1 - box, 0)
        if key not in keys:
            keys[key] = len(kinds)
            kinds.append(_object_kind(scene, box))
            if owner >= 0:
                rooms.append(scene.objects[owner].room)
            else:
                x, z = (
                    float(scene.lo[box, 0] + scene.hi[box, 0]) / 2,
                    float(scene.lo[box, 2] + scene.hi[box, 2]) / 2,
                )
                inside = [
                    r for r, (x0, z0, x1, z1) in enumerate(scene.rooms) if x0 <= x <= x1 and z0 <= z <= z1
                ]
                rooms.append(inside[0] if inside else 0)
        box_object[box] = keys[key]
    return box_object, kinds, rooms


def _write_ply(
    path: Path, vertices: np.ndarray, colours: np.ndarray, faces: np.ndarray, object_id: np.ndarray | None
) -> None:
    """Binary little-endian PLY: vertices ``x y z`` float + ``red green blue`` uchar; faces
    ``vertex_indices`` (uchar count, int indices; triangles or quads) + optional int ``object_id``.

    Written here rather than with trimesh, whose meshes hold triangles only: Replica's files hold quads.
    """
    vertex = np.zeros(len(vertices), dtype=[("xyz", "<f4", 3), ("rgb", "u1", 3)])
    vertex["xyz"], vertex["rgb"] = vertices, colours
    fields = [("n", "u1"), ("idx", "<i4", faces.shape[1])] + (
        [("oid", "<i4")] if object_id is not None else []
    )
    face = np.zeros(len(faces), dtype=fields)
    face["n"], face["idx"] = faces.shape[1], faces
    if object_id is not None:
        face["oid"] = object_id
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {len(vertices)}",
        *(f"property float {axis}" for axis in "xyz"),
        *(f"property uchar {name}" for name in ("red", "green", "blue")),
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        *(["property int object_id"] if object_id is not None else []),
        "end_header",
    ]
    path.write_bytes(("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face.tobytes())


def _box_range(lo: np.ndarray, hi: np.ndarray) -> list[float]:
    """File-frame ``[xlo, ylo, zlo, xhi, yhi, zhi]`` of a Habitat box (extents taken in absolute value)."""
    a, b = _to_file(lo), _to_file(hi)
    return [*np.minimum(a, b).tolist(), *np.maximum(a, b).tolist()]


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.6f}" for v in values)


def _house_text(
    house: str, levels: Sequence[tuple[Scene, np.ndarray, list[str], list[int]]], faces: int
) -> str:
    """The ``.house`` file of stacked levels ``(scene, box_object, kinds, rooms)`` (object ids: global)."""
    kinds = sorted({kind for _, _, level_kinds, _ in levels for kind in level_kinds if kind != "rug"})
    category = {kind: index for index, kind in enumerate(kinds)}
    lines_l, lines_r, lines_o = [], [], []
    region, first = 0, 0
    everything = []
    for level, (scene, box_object, level_kinds, rooms) in enumerate(levels):
        lo, hi = scene.lo.double().numpy(), scene.hi.double().numpy()
        level_box = _box_range(lo.min(0), hi.max(0))
        everything.append(level_box)
        centre = [(level_box[i] + level_box[i + 3]) / 2 for i in range(3)]
        lines_l.append(f"L {level} {len(scene.rooms)} - {_fmt(centre)} {_fmt(level_box)} 0 0 0 0 0")
        floor_y, ceiling_y = (
            float(lo[:, 1].min()),
            float(scene.hi[scene.ceiling].max() if bool(scene.ceiling.any()) else hi[:, 1].max()),
        )
        for r, (x0, z0, x1, z1) in enumerate(scene.rooms):
            box = _box_range(np.array([x0, floor_y, z0]), np.array([x1, ceiling_y, z1]))
            centre = [(box[i] + box[i + 3]) / 2 for i in range(3)]
            lines_r.append(
                f"R {region + r} {level} 0 0 l {_fmt(centre)} {_fmt(box)} {ceiling_y - floor_y:.6f} 0 0 0 0"
            )
        for obj in range(len(level_kinds)):
            members = box_object == obj
            box = _box_range(lo[members].min(0), hi[members].max(0))
            centre = [(box[i] + box[i + 3]) / 2 for i in range(3)]
            radii = [(box[i + 3] - box[i]) / 2 for i in range(3)]
            cat = category.get(level_kinds[obj], -1)
            axes = "1 0 0 0 1 0"  # the box's axes a0, a1 (file frame)
            where = f"{first + obj} {region + rooms[obj]} {cat}"
            lines_o.append(f"O {where} {_fmt(centre)} {axes} {_fmt(radii)} 0 0 0 0 0 0 0 0")
        region += len(scene.rooms)
        first += len(level_kinds)
    lines_c = []
    for kind, index in category.items():
        raw, mp_index, mp_name = MP3D_CATEGORIES[kind]
        lines_c.append(f"C {index} {index + 1} {raw.replace(' ', '#')} {mp_index} {mp_name} 0 0 0 0 0")
    bounds = np.asarray(everything)
    total = [*bounds[:, :3].min(0).tolist(), *bounds[:, 3:].max(0).tolist()]
    head = (
        f"H {house} - 0 0 0 {faces} 0 {first} {len(lines_c)} {region} 0 {len(levels)} 0 0 0 0 0 "
        f"{_fmt(total)} 0 0 0 0 0"
    )
    return "\n".join(["ASCII 1.1", head, *lines_l, *lines_r, *lines_c, *lines_o]) + "\n"


def _tour(scene: Scene, frames: int, generator: torch.Generator, rise: float) -> torch.Tensor:
    """``(T, 4, 4)`` camera poses of a tour with Habitat's action sizes, raised by ``rise`` metres."""
    walk = random_walk(scene, frames, generator, step=TOUR_STEP, turn=TOUR_TURN)
    pose = walk.pose.clone()
    pose[:, 1, 3] += rise
    return pose


def _path_entry(pose: torch.Tensor) -> dict[str, list]:
    """``paths.json`` entry of a tour: agent positions (camera - 1.25 m), rotations ``x, y, z, w``, actions
    (1 forward, 2 turn left, 3 turn right, as Habitat numbers them)."""
    positions, rotations = camera_to_world_to_habitat(pose.double())
    positions = positions - torch.tensor([0.0, CAMERA_HEIGHT, 0.0], dtype=torch.float64)
    forward = -pose[:, :3, 2].double()  # OpenCV z is the view direction; Habitat's forward is -z of GL
    yaw = torch.atan2(-forward[:, 0], -forward[:, 2])
    turn = torch.remainder(yaw[1:] - yaw[:-1] + math.pi, 2 * math.pi) - math.pi
    moved = (positions[1:] - positions[:-1]).norm(dim=1) > 1e-6
    actions = torch.where(moved, 1, torch.where(turn > 0, 2, 3)).tolist()
    return {"positions": positions.tolist(), "orientations": rotations.tolist(), "actions": actions}


def _dims(scene: Scene) -> dict[str, list[float]]:
    """``houses_dim.json`` entry: ``center`` and ``sizes`` (Habitat metres) of the scene's boxes."""
    lo, hi = scene.lo.double().amin(0), scene.hi.double().amax(0)
    return {"center": ((lo + hi) / 2).tolist(), "sizes": (hi - lo).tolist()}


def _generate(seed: int, number: int, tour_frames: int, rise: float) -> tuple[Scene, torch.Tensor]:
    """Scene ``number`` of the procedural world, raised by ``rise`` metres, and its tour."""
    generator = scene_generator(seed, number)
    scene = generate_scene(generator)
    tour = _tour(scene, tour_frames, generator, rise)
    lift = torch.tensor([0.0, rise, 0.0])
    return replace(scene, lo=scene.lo + lift, hi=scene.hi + lift, height=scene.height + rise), tour


def export_matterport(
    root: str | Path,
    envs: Mapping[str, int],
    levels: int = 1,
    seed: int = 0,
    tour_frames: int = 40,
    max_edge: float | None = None,
    texel: float = 0.02,
    page: int = 2048,
) -> list[ExportedScene]:
    """Write procedural houses in Matterport3D's Habitat format, with SMNet's tour and geometry files.

    Args:
        root: output folder (created): ``{house}/{house}.glb``, ``_semantic.ply``, ``.house`` per house,
            and ``paths.json``, ``houses_dim.json``, ``envs_splits.json``.
        envs: houses per split (``{"train": 1, "test": 1}``); scenes are numbered per split as
            :mod:`t4m.world.build` numbers them, so splits never share scenes.
        levels: levels per house (generated scenes stacked :data:`LEVEL_RISE` apart); scenes
            ``{house}_{level}``, all in their house's split.
        seed: world seed; the same arguments give the same files.
        tour_frames: waypoints of each scene's tour (``paths.json``).
        max_edge: longest triangle edge in metres (None: two triangles per box face).
        texel: metres per texel of the baked textures.
        page: side in texels of the texture atlas pages.

    Returns:
        The exported scenes, level by level.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    exported: list[ExportedScene] = []
    splits: dict[str, list[str]] = {}
    for split, count in envs.items():
        if split not in SPLIT_SCENE_OFFSETS:
            raise ValueError(f"unknown split {split!r} in envs; choose from {sorted(SPLIT_SCENE_OFFSETS)}")
        first = SPLIT_SCENE_OFFSETS[split][0]
        for h in range(count):
            house = f"synth{first + h * levels:04d}"
            built = [
                _generate(seed, first + h * levels + k, tour_frames, k * LEVEL_RISE) for k in range(levels)
            ]
            exported += _write_house(root / house, house, built, max_edge, texel, page)
            splits.setdefault(split, []).extend(f"{house}_{k}" for k in range(levels))
    _write_json(root / "paths.json", {e.env: _path_entry(e.tour) for e in exported})
    _write_json(root / "houses_dim.json", {e.env: _dims(e.scene) for e in exported})
    listed = {"envs": sorted(e.env for e in exported)}
    listed.update({f"{split}_envs": splits.get(split, []) for split in ("train", "val", "test")})
    _write_json(root / "envs_splits.json", listed)
    return exported


def _write_json(path: Path, value: object) -> None:
    path.write_text(json.dumps(value) + "\n")


def _write_house(
    folder: Path,
    house: str,
    built: Sequence[tuple[Scene, torch.Tensor]],
    max_edge: float | None,
    texel: float,
    page: int,
) -> list[ExportedScene]:
    folder.mkdir(parents=True, exist_ok=True)
    meshes, levels, out = [], [], []
    first, faces_total = 0, 0
    vertices, faces, object_ids, colours = [], [], [], []
    for level, (scene, tour) in enumerate(built):
        box_object, kinds, rooms = scene_objects(scene)
        mesh = tessellate(scene, max_edge)
        level_meshes, _ = _textured_meshes(scene, mesh, texel, page)
        meshes += level_meshes
        levels.append((scene, box_object, kinds, rooms))
        objects = box_object + first
        out.append(ExportedScene(f"{house}_{level}", scene, objects, tour))
        faces.append(mesh.faces + sum(len(v) for v in vertices))
        vertices.append(_to_file(mesh.vertices))
        object_ids.append(objects[mesh.face_box])
        label = scene.label.numpy()[mesh.face_box]
        colours.append(_object_colours(objects[mesh.face_box], label, mesh.faces, len(mesh.vertices)))
        first += len(kinds)
        faces_total += len(mesh.faces)
    trimesh.Scene(meshes).export(folder / f"{house}.glb", file_type="glb")
    _write_ply(
        folder / f"{house}_semantic.ply",
        np.concatenate(vertices),
        np.concatenate(colours),
        np.concatenate(faces),
        np.concatenate(object_ids),
    )
    (folder / f"{house}.house").write_text(_house_text(house, levels, faces_total))
    return out


def _object_colours(
    face_object: np.ndarray, face_label: np.ndarray, faces: np.ndarray, count: int
) -> np.ndarray:
    """``(V, 3)`` uint8 vertex colours of a semantic mesh: a colour hashed from each vertex's object."""
    colour = np.zeros((count, 3), np.uint8)
    hashed = (face_object[:, None] * np.array([97, 57, 23]) + face_label[:, None] * 11) % 251
    colour[faces.reshape(-1)] = np.repeat(hashed.astype(np.uint8), 3, axis=0)
    return colour


def export_replica(
    root: str | Path,
    scenes: int = 1,
    seed: int = 0,
    tour_frames: int = 40,
    max_edge: float | None = None,
) -> list[ExportedScene]:
    """Write procedural scenes in Replica's Habitat format, with SMNet's tour and geometry files.

    Args:
        root: output folder (created): ``room_{i}/mesh.ply``, ``room_{i}/habitat/mesh_semantic.ply``,
            ``room_{i}/habitat/info_semantic.json``, and ``paths.json``, ``houses_dim.json``.
        scenes: how many scenes (the test split's numbering of :mod:`t4m.world.build`).
        seed: world seed.
        tour_frames: waypoints of each scene's tour.
        max_edge: longest quad edge in metres (None: one quad per box face); vertex colours sample the
            texture at the quads' corners, so a finer mesh keeps more of it (Replica's meshes are dense).

    Returns:
        The exported scenes.
    """
    root = Path(root)
    out = []
    first = SPLIT_SCENE_OFFSETS["test"][0]
    for i in range(scenes):
        scene, tour = _generate(seed, first + i, tour_frames, 0.0)
        env = f"room_{i}"
        folder = root / env
        (folder / "habitat").mkdir(parents=True, exist_ok=True)
        box_object, kinds, _ = scene_objects(scene)
        mesh = tessellate(scene, max_edge)
        quads = _quads(mesh)
        box = mesh.face_box[2 * np.arange(len(quads))]
        colours = _albedo(scene, mesh.quad_box[mesh.vertex_quad], mesh.vertex_st[:, 0], mesh.vertex_st[:, 1])
        plain = scene.kind.numpy()[mesh.quad_box[mesh.vertex_quad]] == _PLAIN
        colours[plain] = (scene.colour_a.numpy()[mesh.quad_box[mesh.vertex_quad[plain]]] * 255).round()
        vertices = _to_file(mesh.vertices)
        _write_ply(folder / "mesh.ply", vertices, colours, quads, None)
        no_colour = np.zeros_like(colours)
        _write_ply(folder / "habitat" / "mesh_semantic.ply", vertices, no_colour, quads, box_object[box])
        classes = sorted({REPLICA_CLASSES[kind] for kind in kinds})
        info = {
            "classes": [{"id": index, "name": name} for index, name in enumerate(classes)],
            "objects": [
                {
                    "id": obj,
                    "class_id": classes.index(REPLICA_CLASSES[kind]),
                    "class_name": REPLICA_CLASSES[kind],
                }
                for obj, kind in enumerate(kinds)
            ],
        }
        _write_json(folder / "habitat" / "info_semantic.json", info)
        out.append(ExportedScene(env, scene, box_object, tour))
    _write_json(root / "paths.json", {e.env: _path_entry(e.tour) for e in out})
    _write_json(root / "houses_dim.json", {e.env: _dims(e.scene) for e in out})
    return out


def _quads(mesh: SceneMesh) -> np.ndarray:
    """``(F / 2, 4)`` quads of a tessellation whose triangles come in pairs ``(a, b, c), (a, c, d)``."""
    return np.concatenate([mesh.faces[0::2], mesh.faces[1::2, 2:]], axis=1)
