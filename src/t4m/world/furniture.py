"""Furniture of the generated world, each object built from several axis-aligned boxes.

Every builder returns a :class:`Furniture` in its local frame: centred on ``x = z = 0``, standing on
``y = 0``, its front facing ``+z`` (a sofa's seat, a bed's foot, a cabinet's doors), its back at
``z = -depth / 2``. Sizes are metres and follow category-typical ranges. :func:`rotate_parts` turns parts
by multiples of 90 degrees about ``y`` and moves them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from t4m.constants import CLASS_NAMES
from t4m.world.draws import chance, uniform
from t4m.world.materials import Material, sample_material

__all__ = [
    "BUILDERS",
    "Furniture",
    "Part",
    "build_bed",
    "build_cabinet",
    "build_chair",
    "build_chest_of_drawers",
    "build_counter",
    "build_fireplace",
    "build_plant",
    "build_shelving",
    "build_sofa",
    "build_table",
    "rotate_parts",
    "table_leg_clearance",
]

_L = {name: index for index, name in enumerate(CLASS_NAMES)}


@dataclass(frozen=True)
class Part:
    """One axis-aligned box.

    Attributes:
        lo: ``(x, y, z)`` minimum corner in metres.
        hi: ``(x, y, z)`` maximum corner in metres.
        label: semantic label (index into ``CLASS_NAMES``).
        material: surface material.
        grain: world axis (0 x, 1 y, 2 z) along which the texture's grain / stripes run.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    label: int
    material: Material
    grain: int = 0


@dataclass(frozen=True)
class Furniture:
    """An object in its local frame: parts plus its footprint ``width`` (x) by ``depth`` (z), metres."""

    parts: list[Part]
    width: float
    depth: float


def _pick(generator: torch.Generator, options: tuple[str, ...]) -> str:
    return options[int(torch.randint(0, len(options), (), generator=generator))]


def _sample(generator: torch.Generator, options: tuple[str, ...]) -> Material:
    """A material of a recipe picked uniformly from ``options`` (repeats weight a recipe)."""
    return sample_material(generator, _pick(generator, options))


def _box(x0, y0, z0, x1, y1, z1, label: int, material: Material, grain: int = 0) -> Part:
    return Part((float(x0), float(y0), float(z0)), (float(x1), float(y1), float(z1)), label, material, grain)


def _legs(
    half_x: float, half_z: float, leg: float, height: float, label: int, material: Material
) -> list[Part]:
    """Four square legs of side ``leg`` from the floor to ``height``, each inside one of the corners
    ``(+-half_x, +-half_z)``, grain vertical."""
    parts = []
    for sx in (-1, 1):
        for sz in (-1, 1):
            x0, z0 = sx * half_x, sz * half_z
            parts.append(
                _box(
                    min(x0, x0 - sx * leg),
                    0,
                    min(z0, z0 - sz * leg),
                    max(x0, x0 - sx * leg),
                    height,
                    max(z0, z0 - sz * leg),
                    label,
                    material,
                    1,
                )
            )
    return parts


def rotate_parts(parts: list[Part], quarter_turns: int, dx: float = 0.0, dz: float = 0.0) -> list[Part]:
    """Rotate parts about the y axis by ``quarter_turns * 90`` degrees, then translate by ``(dx, 0, dz)``.

    The rotation is ``x' = x cos a + z sin a``, ``z' = -x sin a + z cos a`` (a right-handed turn about +y),
    so a local front ``+z`` faces ``+z, +x, -z, -x`` for 0, 1, 2, 3 quarter turns.

    Args:
        parts: boxes in the local frame (metres).
        quarter_turns: number of 90 degree turns (any integer; taken modulo 4).
        dx: x translation in metres, applied after the rotation.
        dz: z translation in metres, applied after the rotation.

    Returns:
        New parts; grain axes along x and z swap for odd turns.
    """
    k = quarter_turns % 4
    cos, sin = ((1, 0), (0, 1), (-1, 0), (0, -1))[k]
    out = []
    for part in parts:
        xs = [x * cos + z * sin for x in (part.lo[0], part.hi[0]) for z in (part.lo[2], part.hi[2])]
        zs = [-x * sin + z * cos for x in (part.lo[0], part.hi[0]) for z in (part.lo[2], part.hi[2])]
        grain = {0: 2, 2: 0}.get(part.grain, part.grain) if k % 2 else part.grain
        out.append(
            replace(
                part,
                lo=(min(xs) + dx, part.lo[1], min(zs) + dz),
                hi=(max(xs) + dx, part.hi[1], max(zs) + dz),
                grain=grain,
            )
        )
    return out


def build_table(generator: torch.Generator, coffee: bool = False) -> Furniture:
    """Table: a top on four legs (coffee tables: low, sometimes with a lower shelf). Long side along x."""
    if coffee:
        length, depth, height = (
            uniform(generator, 0.8, 1.2),
            uniform(generator, 0.45, 0.7),
            uniform(generator, 0.38, 0.5),
        )
    else:
        length, depth, height = (
            uniform(generator, 1.0, 2.0),
            uniform(generator, 0.75, 1.0),
            uniform(generator, 0.72, 0.78),
        )
    wood = _sample(generator, ("wood_light", "wood_dark", "wood_light", "painted_white"))
    legs = wood if chance(generator, 0.6) else _sample(generator, ("metal", "painted_dark"))
    top_t, leg, inset = (
        uniform(generator, 0.03, 0.05),
        uniform(generator, 0.04, 0.07),
        uniform(generator, 0.02, 0.07),
    )
    label = _L["table"]
    parts = [_box(-length / 2, height - top_t, -depth / 2, length / 2, height, depth / 2, label, wood, 0)]
    parts += _legs(length / 2 - inset, depth / 2 - inset, leg, height - top_t, label, legs)
    if coffee and chance(generator, 0.4):
        shelf_y = uniform(generator, 0.08, 0.15)
        parts.append(
            _box(
                -length / 2 + inset + leg,
                shelf_y,
                -depth / 2 + inset + leg,
                length / 2 - inset - leg,
                shelf_y + 0.02,
                depth / 2 - inset - leg,
                label,
                wood,
                0,
            )
        )
    return Furniture(parts, length, depth)


def table_leg_clearance(table: Furniture) -> tuple[float, float]:
    """Half-extents ``(x, z)`` in metres, around the centre of a :func:`build_table` table, free of legs."""
    legs = table.parts[1:5]
    clear_x = min(part.lo[0] if part.lo[0] > 0 else -part.hi[0] for part in legs)
    clear_z = min(part.lo[2] if part.lo[2] > 0 else -part.hi[2] for part in legs)
    return clear_x, clear_z


def build_chair(generator: torch.Generator) -> Furniture:
    """Chair: seat on four legs and a back (solid panel or two posts with a rail) at ``-z``."""
    width, depth = uniform(generator, 0.42, 0.5), uniform(generator, 0.42, 0.5)
    seat_h, seat_t = uniform(generator, 0.42, 0.48), uniform(generator, 0.04, 0.07)
    leg, back_t, back_h = (
        uniform(generator, 0.03, 0.045),
        uniform(generator, 0.03, 0.06),
        uniform(generator, 0.35, 0.5),
    )
    frame = _sample(generator, ("wood_light", "wood_dark", "painted_dark", "metal"))
    if chance(generator, 0.5):
        seat = _sample(generator, ("fabric_sofa", "leather", "painted_colour"))
    else:
        seat = frame
    label = _L["chair"]
    parts = [_box(-width / 2, seat_h - seat_t, -depth / 2, width / 2, seat_h, depth / 2, label, seat, 0)]
    parts += _legs(width / 2, depth / 2, leg, seat_h - seat_t, label, frame)
    top = seat_h + back_h
    if chance(generator, 0.5):
        parts.append(
            _box(-width / 2, seat_h, -depth / 2, width / 2, top, -depth / 2 + back_t, label, seat, 0)
        )
    else:
        post = min(leg, back_t)
        for sx in (-1, 1):
            x0 = sx * width / 2
            parts.append(
                _box(
                    min(x0, x0 - sx * post),
                    seat_h,
                    -depth / 2,
                    max(x0, x0 - sx * post),
                    top - 0.08,
                    -depth / 2 + back_t,
                    label,
                    frame,
                    1,
                )
            )
        parts.append(
            _box(-width / 2, top - 0.08, -depth / 2, width / 2, top, -depth / 2 + back_t, label, frame, 0)
        )
    return Furniture(parts, width, depth)


def build_bed(generator: torch.Generator) -> Furniture:
    """Bed: base, mattress, blanket, headboard at ``-z`` and pillows (cushion label) near it."""
    width = uniform(generator, 0.9, 1.2) if chance(generator, 0.35) else uniform(generator, 1.4, 1.9)
    length, base_h = uniform(generator, 1.95, 2.15), uniform(generator, 0.22, 0.35)
    mattress_h, head_t, head_h = (
        uniform(generator, 0.18, 0.26),
        uniform(generator, 0.05, 0.1),
        uniform(generator, 0.9, 1.3),
    )
    frame = _sample(generator, ("wood_light", "wood_dark", "fabric_sofa", "painted_white"))
    sheet = sample_material(generator, "fabric_bed")
    blanket = _sample(generator, ("fabric_bed", "stripes_bed", "fabric_sofa"))
    label, half_w, back = _L["bed"], width / 2, -length / 2
    top = base_h + mattress_h
    parts = [
        _box(-half_w, 0, back + head_t, half_w, base_h, length / 2, label, frame, 2),
        _box(-half_w + 0.02, base_h, back + head_t, half_w - 0.02, top, length / 2 - 0.02, label, sheet, 0),
        _box(-half_w, 0, back, half_w, head_h, back + head_t, label, frame, 0),
    ]
    fold = back + head_t + uniform(generator, 0.55, 0.8)
    parts.append(_box(-half_w, base_h + 0.05, fold, half_w, top + 0.03, length / 2, label, blanket, 0))
    pillows = 1 if width < 1.3 else 2
    pillow = _sample(generator, ("fabric_bed", "fabric_cushion", "stripes_cushion"))
    slot = (width - 0.1) / pillows
    pw, pd, ph = (
        min(slot - 0.06, uniform(generator, 0.5, 0.7)),
        uniform(generator, 0.3, 0.42),
        uniform(generator, 0.1, 0.18),
    )
    for index in range(pillows):
        cx = -half_w + 0.05 + slot * (index + 0.5)
        z0 = back + head_t + 0.03
        parts.append(_box(cx - pw / 2, top, z0, cx + pw / 2, top + ph, z0 + pd, _L["cushion"], pillow, 0))
    return Furniture(parts, width, length)


def build_sofa(generator: torch.Generator) -> Furniture:
    """Sofa: base, seat, back at ``-z``, two arms, short legs and 1-3 throw cushions against the back."""
    width, depth = uniform(generator, 1.5, 2.4), uniform(generator, 0.8, 1.0)
    seat_h, back_h, arm_h = (
        uniform(generator, 0.4, 0.46),
        uniform(generator, 0.75, 0.92),
        uniform(generator, 0.55, 0.68),
    )
    arm, back_t, leg_h = (
        uniform(generator, 0.12, 0.22),
        uniform(generator, 0.15, 0.25),
        uniform(generator, 0.04, 0.1),
    )
    cover = _sample(generator, ("fabric_sofa", "fabric_sofa", "leather"))
    feet = _sample(generator, ("wood_dark", "metal"))
    label, hw, hd = _L["sofa"], width / 2, depth / 2
    parts = [
        _box(-hw, leg_h, -hd, hw, seat_h - 0.12, hd, label, cover, 0),
        _box(-hw + arm, seat_h - 0.12, -hd + back_t, hw - arm, seat_h, hd, label, cover, 0),
        _box(-hw + arm, seat_h - 0.12, -hd, hw - arm, back_h, -hd + back_t, label, cover, 0),
        _box(-hw, seat_h - 0.12, -hd, -hw + arm, arm_h, hd, label, cover, 2),
        _box(hw - arm, seat_h - 0.12, -hd, hw, arm_h, hd, label, cover, 2),
    ]
    parts += _legs(hw - 0.03, hd - 0.03, 0.05, leg_h, label, feet)
    count = int(torch.randint(1, 4, (), generator=generator))
    inner = width - 2 * arm
    slot = inner / count
    for index in range(count):
        cushion = _sample(generator, ("fabric_cushion", "stripes_cushion"))
        size, thick = min(slot - 0.04, uniform(generator, 0.35, 0.5)), uniform(generator, 0.1, 0.16)
        cx = -hw + arm + slot * (index + 0.5) + uniform(generator, -0.03, 0.03) * (slot - size)
        z0 = -hd + back_t
        parts.append(
            _box(
                cx - size / 2,
                seat_h,
                z0,
                cx + size / 2,
                seat_h + size * 0.9,
                z0 + thick,
                _L["cushion"],
                cushion,
                0,
            )
        )
    return Furniture(parts, width, depth)


def build_shelving(generator: torch.Generator) -> Furniture:
    """Shelving: tall open frame (sides, top, plinth, back) with several shelves holding rows of books."""
    width, depth, height = (
        uniform(generator, 0.6, 1.6),
        uniform(generator, 0.28, 0.42),
        uniform(generator, 0.9, 2.1),
    )
    side, board = uniform(generator, 0.02, 0.035), uniform(generator, 0.02, 0.03)
    wood = _sample(generator, ("wood_light", "wood_dark", "painted_white", "laminate"))
    label, hw, hd = _L["shelving"], width / 2, depth / 2
    parts = [
        _box(-hw, 0, -hd, -hw + side, height, hd, label, wood, 1),
        _box(hw - side, 0, -hd, hw, height, hd, label, wood, 1),
        _box(-hw + side, height - board, -hd, hw - side, height, hd, label, wood, 0),
        _box(-hw + side, 0, -hd + 0.01, hw - side, 0.08, hd, label, wood, 0),
        _box(-hw + side, 0.08, -hd, hw - side, height - board, -hd + 0.01, label, wood, 1),
    ]
    levels = max(2, int((height - 0.1) / uniform(generator, 0.3, 0.4)))
    pitch = (height - 0.08 - board) / levels
    for level in range(levels):
        y0 = 0.08 + level * pitch
        if level > 0:
            parts.append(_box(-hw + side, y0, -hd + 0.01, hw - side, y0 + board, hd, label, wood, 0))
        if chance(generator, 0.8):
            books = sample_material(generator, "books")
            fill = uniform(generator, 0.4, 1.0) * (width - 2 * side - 0.02)
            x0 = -hw + side + 0.01 + uniform(generator, 0.0, 1.0) * (width - 2 * side - 0.02 - fill)
            top = y0 + board + min(pitch - board - 0.03, uniform(generator, 0.18, 0.3))
            parts.append(
                _box(
                    x0,
                    y0 + board,
                    -hd + 0.01,
                    x0 + fill,
                    top,
                    -hd + 0.01 + depth * uniform(generator, 0.6, 0.85),
                    label,
                    books,
                    0,
                )
            )
    return Furniture(parts, width, depth)


def _fronts(generator, parts, label, x0, x1, y0, y1, z, rows, cols, front, handle) -> None:
    """Append a grid of door / drawer fronts (with handles) on the plane ``z``, over x0..x1 by y0..y1."""
    gap = uniform(generator, 0.006, 0.015)
    w, h = (x1 - x0) / cols, (y1 - y0) / rows
    for r in range(rows):
        for c in range(cols):
            fx0, fy0 = x0 + c * w + gap / 2, y0 + r * h + gap / 2
            fx1, fy1 = fx0 + w - gap, fy0 + h - gap
            parts.append(_box(fx0, fy0, z, fx1, fy1, z + 0.018, label, front, 0))
            hx = (fx0 + fx1) / 2 if rows > cols else (fx1 - 0.05 if c % 2 == 0 else fx0 + 0.05)
            hy = (fy0 + fy1) / 2 if rows > cols else fy1 - min(0.15, h / 3)
            hw, hh = (0.06, 0.012) if rows > cols else (0.012, 0.06)
            parts.append(_box(hx - hw, hy - hh, z + 0.018, hx + hw, hy + hh, z + 0.035, label, handle, 0))


def build_chest_of_drawers(generator: torch.Generator) -> Furniture:
    """Chest of drawers: body on a plinth with 3-5 rows of drawer fronts (1-2 columns) and handles."""
    width, depth, height = (
        uniform(generator, 0.6, 1.4),
        uniform(generator, 0.4, 0.55),
        uniform(generator, 0.7, 1.3),
    )
    body = _sample(generator, ("wood_light", "wood_dark", "painted_white", "painted_colour"))
    front = body if chance(generator, 0.6) else _sample(generator, ("wood_light", "laminate"))
    handle = _sample(generator, ("metal", "wood_dark"))
    label, hw, hd = _L["chest_of_drawers"], width / 2, depth / 2
    plinth, top_t = uniform(generator, 0.05, 0.12), uniform(generator, 0.02, 0.04)
    parts = [
        _box(-hw + 0.02, 0, -hd, hw - 0.02, plinth, hd - 0.07, label, body, 0),
        _box(-hw, plinth, -hd, hw, height - top_t, hd - 0.055, label, body, 0),
        _box(-hw, height - top_t, -hd, hw, height, hd - 0.035, label, body, 0),
    ]
    rows = int(torch.randint(3, 6, (), generator=generator))
    cols = 2 if width > 1.0 and chance(generator, 0.5) else 1
    _fronts(
        generator,
        parts,
        label,
        -hw + 0.02,
        hw - 0.02,
        plinth + 0.01,
        height - top_t - 0.01,
        hd - 0.055,
        rows,
        cols,
        front,
        handle,
    )
    return Furniture(parts, width, depth)


def build_cabinet(generator: torch.Generator) -> Furniture:
    """Cabinet: closed body on a plinth with 1-2 doors (low sideboard or tall cupboard)."""
    width, depth = uniform(generator, 0.5, 1.2), uniform(generator, 0.4, 0.6)
    height = uniform(generator, 0.75, 1.0) if chance(generator, 0.55) else uniform(generator, 1.6, 2.1)
    body = _sample(generator, ("painted_white", "laminate", "wood_light", "painted_dark"))
    door = body if chance(generator, 0.5) else _sample(generator, ("wood_light", "laminate"))
    handle = sample_material(generator, "metal")
    label, hw, hd = _L["cabinet"], width / 2, depth / 2
    plinth = uniform(generator, 0.06, 0.12)
    parts = [
        _box(-hw + 0.02, 0, -hd, hw - 0.02, plinth, hd - 0.07, label, body, 0),
        _box(-hw, plinth, -hd, hw, height, hd - 0.035, label, body, 1),
    ]
    cols = 1 if width < 0.6 else 2
    _fronts(
        generator,
        parts,
        label,
        -hw + 0.01,
        hw - 0.01,
        plinth + 0.01,
        height - 0.01,
        hd - 0.035,
        1,
        cols,
        door,
        handle,
    )
    return Furniture(parts, width, depth)


def build_counter(generator: torch.Generator) -> Furniture:
    """Kitchen counter: base units with doors, a stone top and a sink (basin and faucet) on it."""
    length, depth, height = (
        uniform(generator, 1.2, 2.8),
        uniform(generator, 0.58, 0.66),
        uniform(generator, 0.88, 0.94),
    )
    body = _sample(generator, ("painted_white", "laminate", "wood_light", "painted_colour"))
    top = sample_material(generator, "stone_top")
    handle = sample_material(generator, "metal")
    label, hl, hd = _L["counter"], length / 2, depth / 2
    top_t, kick = uniform(generator, 0.03, 0.05), uniform(generator, 0.08, 0.12)
    parts = [
        _box(-hl, 0, -hd, hl, kick, hd - 0.08, label, sample_material(generator, "painted_dark"), 0),
        _box(-hl, kick, -hd, hl, height - top_t, hd - 0.04, label, body, 0),
        _box(-hl, height - top_t, -hd, hl, height, hd, label, top, 0),
    ]
    units = max(2, round(length / 0.6))
    _fronts(
        generator,
        parts,
        label,
        -hl + 0.01,
        hl - 0.01,
        kick + 0.01,
        height - top_t - 0.01,
        hd - 0.04,
        1,
        units,
        body,
        handle,
    )
    sink_mat = _sample(generator, ("metal", "ceramic_white"))
    sw, sd, sh = uniform(generator, 0.45, 0.75), uniform(generator, 0.38, 0.45), uniform(generator, 0.1, 0.18)
    cx = uniform(generator, -hl + sw / 2 + 0.05, hl - sw / 2 - 0.05)
    cz = -hd + 0.08 + sd / 2
    sink = _L["sink"]
    parts.append(
        _box(cx - sw / 2, height, cz - sd / 2, cx + sw / 2, height + sh, cz + sd / 2, sink, sink_mat, 0)
    )
    tap = sample_material(generator, "metal")
    parts.append(_box(cx - 0.02, height, -hd + 0.02, cx + 0.02, height + sh + 0.22, -hd + 0.06, sink, tap, 1))
    parts.append(
        _box(cx - 0.02, height + sh + 0.17, -hd + 0.06, cx + 0.02, height + sh + 0.21, cz, sink, tap, 2)
    )
    return Furniture(parts, length, depth)


def build_fireplace(generator: torch.Generator) -> Furniture:
    """Fireplace set into a wall (back at ``-z``): surround pillars, lintel, mantel, dark firebox, hearth."""
    width, depth, height = (
        uniform(generator, 1.2, 1.8),
        uniform(generator, 0.3, 0.45),
        uniform(generator, 1.0, 1.3),
    )
    surround = _sample(generator, ("brick", "stone_fireplace", "painted_white"))
    mantel = _sample(generator, ("wood_dark", "wood_light", "painted_white"))
    hearth_mat = _sample(generator, ("stone_top", "stone_fireplace"))
    soot = sample_material(generator, "soot")
    label, hw, hd = _L["fireplace"], width / 2, depth / 2
    pillar, lintel, mantel_t = (
        uniform(generator, 0.2, 0.35),
        uniform(generator, 0.15, 0.3),
        uniform(generator, 0.05, 0.08),
    )
    opening = height - mantel_t - lintel
    hearth = uniform(generator, 0.3, 0.45)
    parts = [
        _box(-hw, 0, -hd, -hw + pillar, height - mantel_t, hd, label, surround, 0),
        _box(hw - pillar, 0, -hd, hw, height - mantel_t, hd, label, surround, 0),
        _box(-hw + pillar, opening, -hd, hw - pillar, height - mantel_t, hd, label, surround, 0),
        _box(-hw - 0.06, height - mantel_t, -hd, hw + 0.06, height, hd + 0.05, label, mantel, 0),
        _box(-hw + pillar, 0, -hd, hw - pillar, opening, -hd + 0.08, label, soot, 0),
        _box(-hw + pillar, 0, -hd + 0.08, hw - pillar, 0.03, hd, label, soot, 0),
        _box(-hw - 0.1, 0, hd, hw + 0.1, 0.04, hd + hearth, label, hearth_mat, 0),
    ]
    if chance(generator, 0.6):
        logs = sample_material(generator, "wood_dark")
        span = width - 2 * pillar - 0.1
        parts.append(_box(-span / 3, 0.03, -hd + 0.12, span / 3, 0.12, -hd + 0.22, label, logs, 0))
    return Furniture(rotate_parts(parts, 0, 0.0, -hearth / 2), width + 0.2, depth + hearth)


def build_plant(generator: torch.Generator, small: bool = False) -> Furniture:
    """Plant: pot with soil, a stem and 3-6 overlapping foliage boxes (small plants sit on furniture)."""
    scale = 0.45 if small else 1.0
    pot_w, pot_h = uniform(generator, 0.25, 0.45) * scale, uniform(generator, 0.25, 0.5) * scale
    pot = _sample(generator, ("pot_terracotta", "pot_ceramic"))
    label = _L["plant"]
    parts = [
        _box(-pot_w / 2, 0, -pot_w / 2, pot_w / 2, pot_h, pot_w / 2, label, pot, 1),
        _box(
            -pot_w / 2 + 0.015,
            pot_h,
            -pot_w / 2 + 0.015,
            pot_w / 2 - 0.015,
            pot_h + 0.005,
            pot_w / 2 - 0.015,
            label,
            sample_material(generator, "soil"),
            0,
        ),
    ]
    crown = uniform(generator, 0.5, 1.3) * scale
    stem_h = pot_h + crown * uniform(generator, 0.2, 0.5)
    parts.append(_box(-0.02, pot_h, -0.02, 0.02, stem_h, 0.02, label, sample_material(generator, "stem"), 1))
    leaves = sample_material(generator, "leaves")
    radius = uniform(generator, 0.2, 0.45) * scale
    for _ in range(int(torch.randint(3, 7, (), generator=generator))):
        sx, sy, sz = (uniform(generator, 0.4, 1.0) * radius for _ in range(3))
        cx, cz = uniform(generator, -1, 1) * (radius - sx / 2), uniform(generator, -1, 1) * (radius - sz / 2)
        cy = stem_h + uniform(generator, -0.3, 0.6) * crown * 0.5
        y0 = max(pot_h + 0.01, cy - sy)
        parts.append(
            _box(
                cx - sx / 2,
                y0,
                cz - sz / 2,
                cx + sx / 2,
                y0 + 2 * sy,
                cz + sz / 2,
                label,
                leaves,
                int(torch.randint(0, 3, (), generator=generator)),
            )
        )
    extent = max(pot_w, 2 * radius)
    return Furniture(parts, extent, extent)


BUILDERS = {
    "bed": build_bed,
    "sofa": build_sofa,
    "counter": build_counter,
    "fireplace": build_fireplace,
    "shelving": build_shelving,
    "chest_of_drawers": build_chest_of_drawers,
    "cabinet": build_cabinet,
}
"""Builders of the objects placed with their back against a wall."""
