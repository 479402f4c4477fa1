"""Procedural indoor scenes: one or two furnished rooms as a set of axis-aligned boxes.

:func:`generate_scene` lays out the rooms (floor, walls, ceiling, an optional partition wall with a
doorway), places furniture of every category on an occupancy grid so that objects never interpenetrate
(wall objects back against a wall, tables with chairs -- some pushed under -- and plants in free space, small
plants on tops), adds void clutter (rugs, pictures, windows, doors) and derives the walkable grid used by
trajectories. Everything is drawn from one ``torch.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F

from t4m.constants import CLASS_NAMES
from t4m.world.draws import chance, uniform
from t4m.world.furniture import (
    BUILDERS,
    Furniture,
    Part,
    build_chair,
    build_plant,
    build_table,
    rotate_parts,
    table_leg_clearance,
)
from t4m.world.materials import sample_material

__all__ = ["AGENT_RADIUS", "GRID_RESOLUTION", "Scene", "SceneObject", "generate_scene", "scene_from_boxes"]

GRID_RESOLUTION: float = 0.05
"""Metres per cell of the placement / walkable grids."""
AGENT_RADIUS: float = 0.25
"""Metres kept between a walking camera and any furniture or wall."""
_WALL = 0.15
_VOID = 0


@dataclass(frozen=True)
class SceneObject:
    """One placed piece of furniture.

    Attributes:
        label: its main semantic label.
        rect: footprint ``(x0, z0, x1, z1)`` in world metres.
        room: index of the room it stands in.
    """

    label: int
    rect: tuple[float, float, float, float]
    room: int


@dataclass(frozen=True)
class Scene:
    """A scene as N axis-aligned boxes plus the grids trajectories need.

    Attributes:
        lo: ``(N, 3)`` float32 minimum corners, world metres (y-up, floor at y = 0).
        hi: ``(N, 3)`` float32 maximum corners.
        label: ``(N,)`` long semantic label per box (0 = void: floor, walls, ceiling, clutter).
        kind: ``(N,)`` long texture kind (:data:`t4m.world.materials.TEXTURES`).
        colour_a: ``(N, 3)`` float32 main colour in [0, 1].
        colour_b: ``(N, 3)`` float32 secondary colour in [0, 1].
        scale: ``(N,)`` float32 texture period, metres.
        seed: ``(N,)`` long texture noise seed.
        grain: ``(N,)`` long axis of the texture grain (0 x, 1 y, 2 z).
        object_id: ``(N,)`` long index into ``objects`` of the box's object, -1 for structure and clutter.
        ceiling: ``(N,)`` bool, the ceiling box (never part of the top-down ground truth).
        walkable: ``(Gz, Gx)`` bool, cells where a camera may stand (``AGENT_RADIUS`` from obstacles).
        grid_origin: ``(x, z)`` world metres of the corner of walkable cell (0, 0); cell (r, c) spans
            ``x in origin_x + [c, c + 1) * res``, ``z in origin_z + [r, r + 1) * res``.
        grid_resolution: metres per walkable cell.
        rooms: room interiors ``(x0, z0, x1, z1)`` in world metres.
        objects: the placed furniture.
        light_dir: unit vector towards the directional light (world).
        ambient: ambient share of the lighting in [0, 1].
        tint: RGB multiplier of the light.
        height: ceiling height in metres.
    """

    lo: torch.Tensor
    hi: torch.Tensor
    label: torch.Tensor
    kind: torch.Tensor
    colour_a: torch.Tensor
    colour_b: torch.Tensor
    scale: torch.Tensor
    seed: torch.Tensor
    grain: torch.Tensor
    object_id: torch.Tensor
    ceiling: torch.Tensor
    walkable: torch.Tensor
    grid_origin: tuple[float, float]
    grid_resolution: float
    rooms: tuple[tuple[float, float, float, float], ...]
    objects: tuple[SceneObject, ...]
    light_dir: tuple[float, float, float]
    ambient: float
    tint: tuple[float, float, float]
    height: float

    @property
    def num_boxes(self) -> int:
        """Number of boxes N."""
        return int(self.lo.shape[0])

    def is_walkable(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Whether camera positions are walkable.

        Args:
            x: ``(...)`` world x in metres.
            z: ``(...)`` world z in metres (same shape).

        Returns:
            ``(...)`` bool; False outside the grid.
        """
        col = torch.floor((x - self.grid_origin[0]) / self.grid_resolution).long()
        row = torch.floor((z - self.grid_origin[1]) / self.grid_resolution).long()
        rows, cols = self.walkable.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        value = self.walkable[row.clamp(0, rows - 1), col.clamp(0, cols - 1)]
        return inside & value


def _randint(generator: torch.Generator, low: int, high: int) -> int:
    """Integer in ``[low, high]`` (inclusive)."""
    return int(torch.randint(low, high + 1, (), generator=generator))


def _snap(value: float) -> float:
    return round(value / GRID_RESOLUTION) * GRID_RESOLUTION


def _bbox(parts: list[Part]) -> tuple[float, float, float, float]:
    return (
        min(p.lo[0] for p in parts),
        min(p.lo[2] for p in parts),
        max(p.hi[0] for p in parts),
        max(p.hi[2] for p in parts),
    )


class _Layout:
    """Occupancy bookkeeping on a grid over the interior ``[0, W] x [0, D]`` (x along columns)."""

    def __init__(self, width: float, depth: float) -> None:
        self.cols, self.rows = round(width / GRID_RESOLUTION), round(depth / GRID_RESOLUTION)
        self.occupied = torch.zeros(self.rows, self.cols, dtype=torch.bool)
        self.reserved = torch.zeros(self.rows, self.cols, dtype=torch.bool)

    def _cells(self, rect: tuple[float, float, float, float], margin: float) -> tuple[slice, slice]:
        x0, z0, x1, z1 = rect
        c0 = max(0, math.floor((x0 - margin) / GRID_RESOLUTION + 1e-6))
        c1 = min(self.cols, math.ceil((x1 + margin) / GRID_RESOLUTION - 1e-6))
        r0 = max(0, math.floor((z0 - margin) / GRID_RESOLUTION + 1e-6))
        r1 = min(self.rows, math.ceil((z1 + margin) / GRID_RESOLUTION - 1e-6))
        return slice(r0, r1), slice(c0, c1)

    def free(
        self,
        rect: tuple[float, float, float, float],
        room: tuple[float, float, float, float],
        margin: float = 0.05,
    ) -> bool:
        x0, z0, x1, z1 = rect
        if x0 < room[0] - 1e-6 or z0 < room[1] - 1e-6 or x1 > room[2] + 1e-6 or z1 > room[3] + 1e-6:
            return False
        rows, cols = self._cells(rect, margin)
        return not bool((self.occupied[rows, cols] | self.reserved[rows, cols]).any())

    def occupy(self, rect: tuple[float, float, float, float]) -> None:
        rows, cols = self._cells(rect, 0.0)
        self.occupied[rows, cols] = True

    def reserve(self, rect: tuple[float, float, float, float]) -> None:
        rows, cols = self._cells(rect, 0.0)
        self.reserved[rows, cols] = True


class _SceneBuilder:
    """Collects boxes and objects while a scene is laid out."""

    def __init__(self, generator: torch.Generator, width: float, depth: float, height: float) -> None:
        self.generator = generator
        self.width, self.depth, self.height = width, depth, height
        self.layout = _Layout(width, depth)
        self.parts: list[Part] = []
        self.owner: list[int] = []
        self.ceiling_index = -1
        self.objects: list[SceneObject] = []
        self.rooms: list[tuple[float, float, float, float]] = []

    def add_structure(self, part: Part) -> None:
        self.parts.append(part)
        self.owner.append(-1)

    def add_object(self, parts: list[Part], label: int, room: int, occupy: bool = True) -> int:
        index = len(self.objects)
        rect = _bbox(parts)
        self.objects.append(SceneObject(label, rect, room))
        self.parts.extend(parts)
        self.owner.extend([index] * len(parts))
        if occupy:
            self.layout.occupy(rect)
        return index

    # ----------------------------------------------------------------------------------------- structure
    def build_rooms(self) -> None:
        g, w, d, h = self.generator, self.width, self.depth, self.height
        floor = sample_material(
            g, ("floor_tiles", "floor_planks", "floor_planks", "carpet")[_randint(g, 0, 3)]
        )
        wall = sample_material(g, "wall_paint" if chance(g, 0.7) else "wall_cool")
        self.add_structure(Part((-_WALL, -0.1, -_WALL), (w + _WALL, 0.0, d + _WALL), _VOID, floor, 0))
        self.ceiling_index = len(self.parts)
        self.add_structure(
            Part(
                (-_WALL, h, -_WALL), (w + _WALL, h + 0.1, d + _WALL), _VOID, sample_material(g, "ceiling"), 0
            )
        )
        for lo, hi in (
            ((-_WALL, 0.0, -_WALL), (0.0, h, d + _WALL)),
            ((w, 0.0, -_WALL), (w + _WALL, h, d + _WALL)),
            ((0.0, 0.0, -_WALL), (w, h, 0.0)),
            ((0.0, 0.0, d), (w, h, d + _WALL)),
        ):
            self.add_structure(Part(lo, hi, _VOID, wall, 0))
        if w >= 5.8 and chance(g, 0.6):
            xp = _snap(uniform(g, 0.42, 0.58) * w)
            door_w = _snap(uniform(g, 0.9, 1.2))
            zd = _snap(uniform(g, 0.3, d - door_w - 0.3))
            inner = wall if chance(g, 0.5) else sample_material(g, "wall_paint")
            t = 0.05
            self.add_structure(Part((xp - t, 0.0, 0.0), (xp + t, h, zd), _VOID, inner, 2))
            self.add_structure(Part((xp - t, 0.0, zd + door_w), (xp + t, h, d), _VOID, inner, 2))
            self.add_structure(Part((xp - t, 2.05, zd), (xp + t, h, zd + door_w), _VOID, inner, 2))
            self.layout.occupy((xp - t, 0.0, xp + t, zd))
            self.layout.occupy((xp - t, zd + door_w, xp + t, d))
            self.layout.reserve((xp - 0.9, zd - 0.1, xp + 0.9, zd + door_w + 0.1))
            self.rooms = [(0.0, 0.0, xp - t, d), (xp + t, 0.0, w, d)]
        else:
            self.rooms = [(0.0, 0.0, w, d)]

    def _wall_spot(
        self,
        room: tuple[float, float, float, float],
        side: int,
        along: float,
        width: float,
        depth: float,
        gap: float,
    ) -> tuple[float, float, int] | None:
        """Centre ``(x, z)`` and quarter turns of an object with its back on a room side, or None."""
        x0, z0, x1, z1 = room
        length = (x1 - x0) if side in (0, 1) else (z1 - z0)
        if length < width + 0.02:
            return None
        pos = (x0 if side in (0, 1) else z0) + width / 2 + along * (length - width)
        if side == 0:
            return pos, z0 + gap + depth / 2, 0
        if side == 1:
            return pos, z1 - gap - depth / 2, 2
        if side == 2:
            return x0 + gap + depth / 2, pos, 1
        return x1 - gap - depth / 2, pos, 3

    def place_on_wall(self, furniture: Furniture, label: int, tries: int = 40) -> int | None:
        g = self.generator
        for _ in range(tries):
            room_index = _randint(g, 0, len(self.rooms) - 1)
            room = self.rooms[room_index]
            side = _randint(g, 0, 3)
            spot = self._wall_spot(
                room, side, uniform(g, 0.0, 1.0), furniture.width, furniture.depth, uniform(g, 0.03, 0.08)
            )
            if spot is None:
                continue
            parts = rotate_parts(furniture.parts, spot[2], spot[0], spot[1])
            if self.layout.free(_bbox(parts), room):
                return self.add_object(parts, label, room_index)
        return None

    def place_free(
        self,
        objects: list[tuple[Furniture, int, int, float, float]],
        room_index: int,
        centre: tuple[float, float],
        turns: int,
    ) -> bool:
        """Place a group of objects (furniture, label, local turns, local dx, dz) around ``centre``."""
        room = self.rooms[room_index]
        placed = []
        for furniture, label, k, dx, dz in objects:
            parts = rotate_parts(rotate_parts(furniture.parts, k, dx, dz), turns, centre[0], centre[1])
            if not self.layout.free(_bbox(parts), room):
                return False
            placed.append((parts, label))
        for parts, label in placed:
            self.add_object(parts, label, room_index)
        return True

    def random_centre(self, room_index: int, margin: float) -> tuple[float, float]:
        x0, z0, x1, z1 = self.rooms[room_index]
        g = self.generator
        return uniform(g, x0 + margin, max(x0 + margin, x1 - margin)), uniform(
            g, z0 + margin, max(z0 + margin, z1 - margin)
        )

    # ----------------------------------------------------------------------------------------- furniture
    def table_set(self, tries: int = 30) -> None:
        """A dining table with 2-6 identical chairs around it, some pushed under the top."""
        g = self.generator
        table, chair = build_table(g), build_chair(g)
        clear_x, clear_z = table_leg_clearance(table)
        w, d = chair.width, chair.depth
        seats: list[tuple[int, float, float]] = []
        long_push = min(d - 0.08, table.depth / 2 - 0.03)
        xs = (
            [0.0]
            if clear_x < w + 0.03
            else [-min(clear_x - w / 2 - 0.02, w / 2 + 0.12), min(clear_x - w / 2 - 0.02, w / 2 + 0.12)]
        )
        if clear_x >= w / 2 + 0.02:
            for turns, sign in ((2, 1.0), (0, -1.0)):
                for x in xs:
                    push = uniform(g, 0.05, long_push) if chance(g, 0.5) else -uniform(g, 0.0, 0.25)
                    seats.append((turns, x, sign * (table.depth / 2 + d / 2 - push)))
        if clear_z >= w / 2 + 0.02:
            short_push = table.width / 2 - clear_x - 0.01
            for turns, sign in ((3, 1.0), (1, -1.0)):
                push = uniform(g, 0.0, short_push) if chance(g, 0.5) else -uniform(g, 0.0, 0.25)
                seats.append((turns, sign * (table.width / 2 + d / 2 - push), 0.0))
        order = torch.randperm(len(seats), generator=g).tolist()[: _randint(g, 2, 6)]
        group = [(table, CLASS_NAMES.index("table"), 0, 0.0, 0.0)]
        group += [(chair, CLASS_NAMES.index("chair"), *seats[i]) for i in sorted(order)]
        for attempt in range(2 * tries):
            subset = group if attempt < tries else group[:1]
            room_index = _randint(g, 0, len(self.rooms) - 1)
            if self.place_free(subset, room_index, self.random_centre(room_index, 0.6), _randint(g, 0, 1)):
                return

    def single(self, furniture: Furniture, label: int, tries: int = 30) -> None:
        g = self.generator
        for _ in range(tries):
            room_index = _randint(g, 0, len(self.rooms) - 1)
            centre = self.random_centre(room_index, 0.3 + furniture.width / 2)
            if self.place_free([(furniture, label, 0, 0.0, 0.0)], room_index, centre, _randint(g, 0, 3)):
                return

    def plant_on_top(self) -> None:
        """Put a small plant on the top of a table, chest of drawers or low cabinet."""
        g = self.generator
        candidates = [
            (index, obj)
            for index, obj in enumerate(self.objects)
            if obj.label in (CLASS_NAMES.index(n) for n in ("table", "chest_of_drawers", "cabinet"))
        ]
        if not candidates:
            return
        index, obj = candidates[_randint(g, 0, len(candidates) - 1)]
        parts = [p for p, owner in zip(self.parts, self.owner, strict=True) if owner == index]
        top = max(parts, key=lambda p: p.hi[1])
        if top.hi[1] > 1.1:
            return
        plant = build_plant(g, small=True)
        half = plant.width / 2
        if top.hi[0] - top.lo[0] < plant.width + 0.1 or top.hi[2] - top.lo[2] < plant.depth + 0.1:
            return
        cx = uniform(g, top.lo[0] + half + 0.05, top.hi[0] - half - 0.05)
        cz = uniform(g, top.lo[2] + half + 0.05, top.hi[2] - half - 0.05)
        lifted = [
            replace(p, lo=(p.lo[0], p.lo[1] + top.hi[1], p.lo[2]), hi=(p.hi[0], p.hi[1] + top.hi[1], p.hi[2]))
            for p in rotate_parts(plant.parts, 0, cx, cz)
        ]
        self.add_object(lifted, CLASS_NAMES.index("plant"), obj.room, occupy=False)

    # ----------------------------------------------------------------------------------------- clutter
    def _on_wall(
        self, side: int, along: float, width: float, y0: float, y1: float, out: float, material_name: str
    ) -> None:
        """A thin void panel on an outer wall face, ``out`` metres proud of it."""
        g, w, d = self.generator, self.width, self.depth
        length = w if side in (0, 1) else d
        a = along * (length - width)
        material = sample_material(g, material_name)
        if side == 0:
            part = Part((a, y0, 0.0), (a + width, y1, out), _VOID, material, 0)
        elif side == 1:
            part = Part((a, y0, d - out), (a + width, y1, d), _VOID, material, 0)
        elif side == 2:
            part = Part((0.0, y0, a), (out, y1, a + width), _VOID, material, 2)
        else:
            part = Part((w - out, y0, a), (w, y1, a + width), _VOID, material, 2)
        self.add_structure(part)

    def door(self) -> None:
        g = self.generator
        side, width = _randint(g, 0, 3), uniform(g, 0.8, 0.95)
        length = self.width if side in (0, 1) else self.depth
        along = uniform(g, 0.05, 0.95)
        self._on_wall(side, along, width, 0.0, 2.05, 0.02, "door")
        a = along * (length - width)
        reserve = {
            0: (a, 0.0, a + width, 0.9),
            1: (a, self.depth - 0.9, a + width, self.depth),
            2: (0.0, a, 0.9, a + width),
            3: (self.width - 0.9, a, self.width, a + width),
        }[side]
        self.layout.reserve(reserve)

    def clutter(self) -> None:
        g = self.generator
        for _ in range(_randint(g, 0, 2)):
            self._on_wall(
                _randint(g, 0, 3),
                uniform(g, 0.1, 0.9),
                uniform(g, 0.8, 1.6),
                uniform(g, 0.8, 1.0),
                uniform(g, 1.9, 2.3),
                0.008,
                "window",
            )
        for _ in range(_randint(g, 0, 3)):
            y0 = uniform(g, 1.2, 1.6)
            self._on_wall(
                _randint(g, 0, 3),
                uniform(g, 0.05, 0.95),
                uniform(g, 0.3, 1.0),
                y0,
                y0 + uniform(g, 0.3, 0.7),
                0.015,
                "picture",
            )
        for room in self.rooms:
            if chance(g, 0.5):
                x0, z0, x1, z1 = room
                rw, rd = min(uniform(g, 1.2, 2.5), x1 - x0 - 0.4), min(uniform(g, 1.0, 2.0), z1 - z0 - 0.4)
                cx, cz = (
                    uniform(g, x0 + 0.2 + rw / 2, x1 - 0.2 - rw / 2),
                    uniform(g, z0 + 0.2 + rd / 2, z1 - 0.2 - rd / 2),
                )
                self.add_structure(
                    Part(
                        (cx - rw / 2, 0.0, cz - rd / 2),
                        (cx + rw / 2, 0.006, cz + rd / 2),
                        _VOID,
                        sample_material(g, "rug"),
                        0,
                    )
                )

    # ----------------------------------------------------------------------------------------- output
    def walkable(self) -> torch.Tensor:
        k = math.ceil(AGENT_RADIUS / GRID_RESOLUTION)
        occupied = F.pad(self.layout.occupied.float()[None, None], (1, 1, 1, 1), value=1.0)
        grown = F.max_pool2d(occupied, kernel_size=2 * k + 1, stride=1, padding=k)
        return grown[0, 0, 1:-1, 1:-1] < 0.5


def _furnish(builder: _SceneBuilder) -> None:
    g = builder.generator
    label = CLASS_NAMES.index
    if chance(g, 0.7):
        builder.door()
    plan = [
        ("bed", 0.8, 1),
        ("counter", 0.85, 1),
        ("sofa", 0.9, 1),
        ("fireplace", 0.8, 1),
        ("shelving", 0.95, 2),
        ("cabinet", 0.95, 2),
        ("chest_of_drawers", 0.9, 2),
    ]
    for name, p, most in plan:
        if chance(g, p):
            for _ in range(_randint(g, 1, most)):
                builder.place_on_wall(BUILDERS[name](g), label(name))
    if chance(g, 0.95):
        builder.table_set()
    if chance(g, 0.5):
        builder.single(build_table(g, coffee=True), label("table"))
    for _ in range(_randint(g, 1, 3)):
        plant = build_plant(g)
        if chance(g, 0.5):
            builder.place_on_wall(plant, label("plant"), tries=20)
        else:
            builder.single(plant, label("plant"))
    for _ in range(_randint(g, 0, 2)):
        builder.single(build_chair(g), label("chair"))
    if chance(g, 0.4):
        builder.plant_on_top()
    builder.clutter()


def generate_scene(generator: torch.Generator) -> Scene:
    """Lay out and furnish a random scene.

    Args:
        generator: the only source of randomness; the same generator state gives the same scene.

    Returns:
        A :class:`Scene`. The interior spans 4.5-8 m by 4-7 m (world axes possibly swapped and the whole
        scene shifted by a few metres), ceilings 2.5-3 m, floor at y = 0.
    """
    g = generator
    width, depth, height = _snap(uniform(g, 4.5, 8.0)), _snap(uniform(g, 4.0, 7.0)), uniform(g, 2.5, 3.0)
    builder = _SceneBuilder(g, width, depth, height)
    builder.build_rooms()
    _furnish(builder)

    parts = builder.parts
    lo = torch.tensor([p.lo for p in parts], dtype=torch.float32)
    hi = torch.tensor([p.hi for p in parts], dtype=torch.float32)
    grain = torch.tensor([p.grain for p in parts], dtype=torch.long)
    walkable = builder.walkable()
    rooms = list(builder.rooms)
    objects = list(builder.objects)
    swap = chance(g, 0.5)
    offset = (_snap(uniform(g, -4.0, 4.0)), _snap(uniform(g, -4.0, 4.0)))
    if swap:
        lo, hi = lo[:, [2, 1, 0]], hi[:, [2, 1, 0]]
        grain = torch.where(grain == 1, grain, 2 - grain)
        walkable = walkable.T.contiguous()
        rooms = [(r[1], r[0], r[3], r[2]) for r in rooms]
        objects = [replace(o, rect=(o.rect[1], o.rect[0], o.rect[3], o.rect[2])) for o in objects]
    shift = torch.tensor([offset[0], 0.0, offset[1]])
    rooms = [(r[0] + offset[0], r[1] + offset[1], r[2] + offset[0], r[3] + offset[1]) for r in rooms]
    objects = [
        replace(
            o,
            rect=(o.rect[0] + offset[0], o.rect[1] + offset[1], o.rect[2] + offset[0], o.rect[3] + offset[1]),
        )
        for o in objects
    ]
    elevation, azimuth = uniform(g, 0.7, 1.3), uniform(g, 0.0, 2 * math.pi)
    light = (
        math.cos(elevation) * math.cos(azimuth),
        math.sin(elevation),
        math.cos(elevation) * math.sin(azimuth),
    )
    warmth = uniform(g, -0.08, 0.08)
    ceiling = torch.zeros(len(parts), dtype=torch.bool)
    ceiling[builder.ceiling_index] = True
    return Scene(
        lo=lo + shift,
        hi=hi + shift,
        label=torch.tensor([p.label for p in parts], dtype=torch.long),
        kind=torch.tensor([p.material.kind for p in parts], dtype=torch.long),
        colour_a=torch.tensor([p.material.colour_a for p in parts], dtype=torch.float32),
        colour_b=torch.tensor([p.material.colour_b for p in parts], dtype=torch.float32),
        scale=torch.tensor([p.material.scale for p in parts], dtype=torch.float32),
        seed=torch.tensor([p.material.seed for p in parts], dtype=torch.long),
        grain=grain,
        object_id=torch.tensor(builder.owner, dtype=torch.long),
        ceiling=ceiling,
        walkable=walkable,
        grid_origin=offset,
        grid_resolution=GRID_RESOLUTION,
        rooms=tuple(rooms),
        objects=tuple(objects),
        light_dir=light,
        ambient=uniform(g, 0.35, 0.55),
        tint=(1.0 + warmth, 1.0, 1.0 - warmth),
        height=height,
    )


def scene_from_boxes(
    lo: torch.Tensor, hi: torch.Tensor, label: torch.Tensor, ceiling_index: int = -1
) -> Scene:
    """A plain scene of given boxes (flat grey material, no walkable space): for tests and examples.

    Args:
        lo: ``(N, 3)`` box minimum corners in metres.
        hi: ``(N, 3)`` box maximum corners in metres, ``hi >= lo``.
        label: ``(N,)`` integer labels.
        ceiling_index: index of the box to treat as the ceiling, -1 for none.

    Returns:
        A :class:`Scene` with a single room spanning the boxes' footprint and no objects.
    """
    if lo.ndim != 2 or lo.shape[-1] != 3 or lo.shape != hi.shape:
        raise ValueError(
            f"lo and hi must both have shape (N, 3), got {tuple(lo.shape)} and {tuple(hi.shape)}"
        )
    if label.shape != lo.shape[:1]:
        raise ValueError(f"label must have shape (N,) = ({lo.shape[0]},), got {tuple(label.shape)}")
    if bool((hi < lo).any()):
        raise ValueError("every box needs hi >= lo on all three axes")
    count = lo.shape[0]
    ceiling = torch.zeros(count, dtype=torch.bool)
    if ceiling_index >= 0:
        ceiling[ceiling_index] = True
    x0, z0 = float(lo[:, 0].min()), float(lo[:, 2].min())
    x1, z1 = float(hi[:, 0].max()), float(hi[:, 2].max())
    return Scene(
        lo=lo.to(torch.float32),
        hi=hi.to(torch.float32),
        label=label.to(torch.long),
        kind=torch.zeros(count, dtype=torch.long),
        colour_a=torch.full((count, 3), 0.6),
        colour_b=torch.full((count, 3), 0.4),
        scale=torch.ones(count),
        seed=torch.arange(count, dtype=torch.long),
        grain=torch.zeros(count, dtype=torch.long),
        object_id=torch.full((count,), -1, dtype=torch.long),
        ceiling=ceiling,
        walkable=torch.zeros(1, 1, dtype=torch.bool),
        grid_origin=(x0, z0),
        grid_resolution=GRID_RESOLUTION,
        rooms=((x0, z0, x1, z1),),
        objects=(),
        light_dir=(0.0, 1.0, 0.0),
        ambient=0.5,
        tint=(1.0, 1.0, 1.0),
        height=float(hi[:, 1].max()),
    )
