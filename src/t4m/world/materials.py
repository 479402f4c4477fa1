"""Materials of the generated world: per-category colour statistics and procedural textures.

A :class:`Material` is a texture kind plus two colours and a scale, sampled per object from a named recipe
(``sample_material``) so that colours vary within a category-typical range. Textures are evaluated in
box-surface coordinates (metres) by :func:`shade_texture` with integer-hash value noise: deterministic,
no random state, no global RNG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from t4m.world.draws import uniform

__all__ = [
    "RECIPES",
    "TEXTURES",
    "Material",
    "hsv_to_rgb",
    "sample_material",
    "shade_texture",
    "value_noise",
]

TEXTURES: tuple[str, ...] = (
    "plain",
    "wood",
    "fabric",
    "tiles",
    "planks",
    "brick",
    "stripes",
    "leaves",
    "stone",
    "books",
    "metal",
    "carpet",
)
"""Texture kinds; a material's ``kind`` indexes this tuple."""

_KIND = {name: index for index, name in enumerate(TEXTURES)}


@dataclass(frozen=True)
class Material:
    """One sampled surface material.

    Attributes:
        kind: index into :data:`TEXTURES`.
        colour_a: main RGB colour in [0, 1].
        colour_b: secondary RGB colour in [0, 1] (grain, grout, mortar, stripes, shadows).
        scale: texture period in metres (plank width, tile size, stripe width, grain spacing).
        seed: integer that decorrelates the noise of different objects.
    """

    kind: int
    colour_a: tuple[float, float, float]
    colour_b: tuple[float, float, float]
    scale: float
    seed: int


@dataclass(frozen=True)
class _Recipe:
    """HSV ranges (hue in degrees, saturation and value in [0, 1]) of a material's two colours."""

    texture: str
    hue: tuple[float, float]
    sat: tuple[float, float]
    val: tuple[float, float]
    scale: tuple[float, float]
    hue_b: tuple[float, float] | None = None
    sat_b: tuple[float, float] | None = None
    val_b: tuple[float, float] | None = None
    darken: tuple[float, float] = (0.55, 0.8)
    """Value factor of colour b relative to colour a when no explicit b ranges are given."""


RECIPES: dict[str, _Recipe] = {
    # Structure and void clutter.
    "wall_paint": _Recipe("plain", (20, 60), (0.02, 0.2), (0.72, 0.95), (0.5, 1.0)),
    "wall_cool": _Recipe("plain", (150, 230), (0.04, 0.2), (0.65, 0.9), (0.5, 1.0)),
    "ceiling": _Recipe("plain", (30, 50), (0.0, 0.05), (0.88, 0.98), (1.0, 2.0)),
    "floor_tiles": _Recipe("tiles", (20, 50), (0.05, 0.3), (0.55, 0.9), (0.3, 0.6), darken=(0.5, 0.7)),
    "floor_planks": _Recipe("planks", (20, 38), (0.35, 0.65), (0.35, 0.75), (0.12, 0.2)),
    "carpet": _Recipe("carpet", (0, 360), (0.05, 0.35), (0.3, 0.6), (0.01, 0.02)),
    "rug": _Recipe(
        "stripes",
        (0, 360),
        (0.3, 0.7),
        (0.3, 0.7),
        (0.08, 0.3),
        hue_b=(0, 360),
        sat_b=(0.2, 0.6),
        val_b=(0.5, 0.9),
    ),
    "picture": _Recipe(
        "stripes",
        (0, 360),
        (0.3, 0.8),
        (0.3, 0.9),
        (0.05, 0.2),
        hue_b=(0, 360),
        sat_b=(0.2, 0.8),
        val_b=(0.2, 0.9),
    ),
    "window": _Recipe("plain", (195, 215), (0.1, 0.3), (0.9, 1.0), (1.0, 2.0)),
    "door": _Recipe("wood", (25, 40), (0.2, 0.5), (0.45, 0.85), (0.05, 0.1)),
    # Furniture.
    "wood_light": _Recipe("wood", (25, 42), (0.35, 0.6), (0.55, 0.85), (0.03, 0.08)),
    "wood_dark": _Recipe("wood", (10, 30), (0.45, 0.75), (0.18, 0.42), (0.03, 0.08)),
    "painted_white": _Recipe("plain", (30, 60), (0.0, 0.08), (0.82, 0.97), (0.5, 1.0)),
    "painted_dark": _Recipe("plain", (180, 240), (0.05, 0.3), (0.12, 0.3), (0.5, 1.0)),
    "painted_colour": _Recipe("plain", (0, 360), (0.25, 0.6), (0.4, 0.8), (0.5, 1.0)),
    "laminate": _Recipe("plain", (20, 45), (0.05, 0.25), (0.55, 0.85), (0.5, 1.0)),
    "fabric_sofa": _Recipe("fabric", (0, 360), (0.1, 0.5), (0.25, 0.7), (0.01, 0.03), darken=(0.8, 0.92)),
    "leather": _Recipe("plain", (10, 30), (0.5, 0.8), (0.12, 0.35), (0.3, 0.6)),
    "fabric_bed": _Recipe("fabric", (0, 360), (0.0, 0.25), (0.7, 0.97), (0.01, 0.03), darken=(0.85, 0.95)),
    "stripes_bed": _Recipe(
        "stripes",
        (180, 260),
        (0.2, 0.6),
        (0.4, 0.85),
        (0.05, 0.15),
        hue_b=(0, 60),
        sat_b=(0.0, 0.2),
        val_b=(0.8, 0.97),
    ),
    "fabric_cushion": _Recipe("fabric", (0, 360), (0.45, 0.9), (0.5, 0.95), (0.01, 0.02), darken=(0.8, 0.92)),
    "stripes_cushion": _Recipe(
        "stripes",
        (0, 360),
        (0.5, 0.9),
        (0.5, 0.95),
        (0.03, 0.07),
        hue_b=(0, 360),
        sat_b=(0.0, 0.3),
        val_b=(0.85, 1.0),
    ),
    "books": _Recipe(
        "books",
        (0, 360),
        (0.4, 0.85),
        (0.25, 0.8),
        (0.02, 0.045),
        hue_b=(20, 40),
        sat_b=(0.2, 0.5),
        val_b=(0.05, 0.15),
    ),
    "leaves": _Recipe("leaves", (85, 135), (0.45, 0.85), (0.35, 0.7), (0.03, 0.07), darken=(0.25, 0.45)),
    "stem": _Recipe("wood", (25, 45), (0.4, 0.7), (0.2, 0.4), (0.02, 0.04)),
    "pot_terracotta": _Recipe("plain", (12, 24), (0.55, 0.8), (0.5, 0.8), (0.3, 0.6)),
    "pot_ceramic": _Recipe("plain", (0, 360), (0.0, 0.15), (0.1, 0.95), (0.3, 0.6)),
    "soil": _Recipe("carpet", (20, 35), (0.5, 0.8), (0.1, 0.22), (0.01, 0.02)),
    "stone_top": _Recipe("stone", (0, 60), (0.0, 0.2), (0.15, 0.9), (0.01, 0.02), darken=(0.3, 0.6)),
    "metal": _Recipe("metal", (190, 220), (0.02, 0.1), (0.6, 0.85), (0.01, 0.03)),
    "ceramic_white": _Recipe("plain", (190, 220), (0.0, 0.05), (0.9, 1.0), (0.3, 0.6)),
    "brick": _Recipe(
        "brick",
        (5, 20),
        (0.5, 0.8),
        (0.35, 0.65),
        (0.2, 0.25),
        hue_b=(30, 45),
        sat_b=(0.05, 0.2),
        val_b=(0.6, 0.85),
    ),
    "stone_fireplace": _Recipe(
        "tiles", (25, 45), (0.05, 0.25), (0.45, 0.75), (0.15, 0.3), darken=(0.55, 0.75)
    ),
    "soot": _Recipe("plain", (10, 30), (0.1, 0.4), (0.03, 0.12), (0.3, 0.6)),
}
"""Named material recipes; each samples its colours per object within the given ranges."""


def _hsv(hue: float, sat: float, val: float) -> tuple[float, float, float]:
    rgb = hsv_to_rgb(torch.tensor([[hue / 360.0, sat, val]]))[0]
    return float(rgb[0]), float(rgb[1]), float(rgb[2])


def hsv_to_rgb(hsv: torch.Tensor) -> torch.Tensor:
    """Convert colours from HSV to RGB.

    Args:
        hsv: ``(..., 3)`` hue in [0, 1) (turns), saturation and value in [0, 1].

    Returns:
        ``(..., 3)`` RGB in [0, 1].
    """
    hue, sat, val = hsv.unbind(-1)
    hue6 = (hue % 1.0) * 6.0
    channel = torch.stack([(5.0 + hue6) % 6.0, (3.0 + hue6) % 6.0, (1.0 + hue6) % 6.0], dim=-1)
    weight = torch.clamp(torch.minimum(channel, 4.0 - channel), 0.0, 1.0)
    return val[..., None] * (1.0 - sat[..., None] * weight)


def sample_material(generator: torch.Generator, recipe: str) -> Material:
    """Sample one object's material from a named recipe of :data:`RECIPES`.

    Args:
        generator: source of randomness (advanced by a few draws).
        recipe: key of :data:`RECIPES`, e.g. ``"wood_light"``, ``"fabric_sofa"``.

    Returns:
        A :class:`Material` with colours in the recipe's HSV ranges.
    """
    if recipe not in RECIPES:
        raise ValueError(f"unknown material recipe {recipe!r}; choose one of {sorted(RECIPES)}")
    spec = RECIPES[recipe]
    hue, sat, val = (
        uniform(generator, *spec.hue),
        uniform(generator, *spec.sat),
        uniform(generator, *spec.val),
    )
    colour_a = _hsv(hue, sat, val)
    if spec.hue_b is not None and spec.sat_b is not None and spec.val_b is not None:
        colour_b = _hsv(
            uniform(generator, *spec.hue_b), uniform(generator, *spec.sat_b), uniform(generator, *spec.val_b)
        )
    else:
        colour_b = _hsv(
            hue + uniform(generator, -8.0, 8.0),
            min(1.0, sat * 1.1),
            val * uniform(generator, *spec.darken),
        )
    scale = uniform(generator, *spec.scale)
    seed = int(torch.randint(0, 2**20, (), generator=generator))
    return Material(kind=_KIND[spec.texture], colour_a=colour_a, colour_b=colour_b, scale=scale, seed=seed)


_MASK = 0x7FFFFFFF


def _hash(ix: torch.Tensor, iy: torch.Tensor, seed: torch.Tensor) -> torch.Tensor:
    """Integer hash of lattice points to floats in [0, 1); all inputs long tensors of one shape."""
    h = ((ix * 73856093) ^ (iy * 19349663) ^ (seed * 83492791)) & _MASK
    h = ((h ^ (h >> 13)) * 1274126177) & _MASK
    h = ((h ^ (h >> 16)) * 668265263) & _MASK
    return (h ^ (h >> 15)).to(torch.float32) / float(_MASK)


def value_noise(s: torch.Tensor, t: torch.Tensor, seed: torch.Tensor, octaves: int = 1) -> torch.Tensor:
    """Smooth 2D value noise (fractal sum of ``octaves`` octaves), in [0, 1].

    Args:
        s: ``(M,)`` first coordinate in lattice units (one lattice cell per unit).
        t: ``(M,)`` second coordinate in lattice units.
        seed: ``(M,)`` long, decorrelates independent noise fields.
        octaves: number of octaves, each at twice the frequency and half the amplitude.

    Returns:
        ``(M,)`` float32 noise.
    """
    total = torch.zeros_like(s)
    norm = 0.0
    for octave in range(octaves):
        freq, amp = 2.0**octave, 0.5**octave
        ss, tt = s * freq + 17.0 * octave, t * freq + 31.0 * octave
        s0, t0 = torch.floor(ss), torch.floor(tt)
        fs, ft = ss - s0, tt - t0
        fs, ft = fs * fs * (3.0 - 2.0 * fs), ft * ft * (3.0 - 2.0 * ft)
        i0, j0 = s0.long(), t0.long()
        sd = seed + octave
        n00, n10 = _hash(i0, j0, sd), _hash(i0 + 1, j0, sd)
        n01, n11 = _hash(i0, j0 + 1, sd), _hash(i0 + 1, j0 + 1, sd)
        top = n00 + (n10 - n00) * fs
        bottom = n01 + (n11 - n01) * fs
        total = total + amp * (top + (bottom - top) * ft)
        norm += amp
    return total / norm


def _mix(a: torch.Tensor, b: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return a + (b - a) * w[:, None]


def _plain(s, t, a, b, scale, seed):
    n = value_noise(s / scale * 4.0, t / scale * 4.0, seed, octaves=2)
    return a * (0.94 + 0.12 * n)[:, None]


def _wood(s, t, a, b, scale, seed):
    warp = value_noise(s * 1.5, t / scale * 0.8, seed, octaves=2)
    grain = 0.5 + 0.5 * torch.sin(2.0 * math.pi * (t / scale + 3.0 * warp))
    fine = value_noise(s * 40.0, t * 8.0 / scale, seed + 7)
    return _mix(a, b, 0.75 * grain**3 + 0.25 * fine)


def _fabric(s, t, a, b, scale, seed):
    weave = 0.5 + 0.25 * (torch.sin(2 * math.pi * s / scale) + torch.sin(2 * math.pi * t / scale))
    mottle = value_noise(s * 6.0, t * 6.0, seed, octaves=3)
    return _mix(a, b, 0.4 * weave + 0.6 * mottle)


def _grid(s, t, a, b, scale, seed, aspect, offset, grout):
    """Tiles / bricks: cells of ``scale x scale*aspect`` metres, odd rows shifted by ``offset`` cells."""
    row = torch.floor(t / (scale * aspect))
    col_coord = s / scale + offset * (row % 2)
    col = torch.floor(col_coord)
    fs, ft = col_coord - col, t / (scale * aspect) - row
    line_s, line_t = grout / scale, grout / (scale * aspect)
    in_grout = (fs < line_s) | (ft < line_t)
    tone = _hash(col.long(), row.long(), seed)
    speck = value_noise(s * 30.0, t * 30.0, seed + 3)
    tile = a * (0.85 + 0.2 * tone + 0.1 * speck)[:, None]
    return torch.where(in_grout[:, None], b, tile)


def _tiles(s, t, a, b, scale, seed):
    return _grid(s, t, a, b, scale, seed, aspect=1.0, offset=0.0, grout=0.012)


def _brick(s, t, a, b, scale, seed):
    return _grid(s, t, a, b, scale, seed, aspect=0.32, offset=0.5, grout=0.012)


def _planks(s, t, a, b, scale, seed):
    row = torch.floor(t / scale)
    length = 1.2
    col = torch.floor(s / length + _hash(row.long(), torch.ones_like(row.long()), seed))
    tone = _hash(col.long(), row.long(), seed + 11)
    grain = _wood(s, t, a, b, scale / 6.0, seed + row.long())
    seam = (t / scale - row) < 0.04
    plank = grain * (0.82 + 0.3 * tone)[:, None]
    return torch.where(seam[:, None], b * 0.7, plank)


def _stripes(s, t, a, b, scale, seed):
    stripe = torch.floor(t / scale) % 2
    mottle = value_noise(s * 8.0, t * 8.0, seed)
    return _mix(a, b, stripe) * (0.92 + 0.12 * mottle)[:, None]


def _leaves(s, t, a, b, scale, seed):
    n = value_noise(s / scale, t / scale, seed, octaves=3)
    tone = value_noise(s / scale * 0.5, t / scale * 0.5, seed + 5)
    colour = _mix(b, a * (0.8 + 0.4 * tone)[:, None], torch.clamp((n - 0.3) * 2.5, 0.0, 1.0))
    return torch.clamp(colour, 0.0, 1.0)


def _stone(s, t, a, b, scale, seed):
    cloud = value_noise(s * 5.0, t * 5.0, seed, octaves=3)
    speck = _hash(torch.floor(s / scale).long(), torch.floor(t / scale).long(), seed + 2)
    colour = a * (0.8 + 0.35 * cloud)[:, None]
    return torch.where((speck > 0.85)[:, None], b, colour)


def _books(s, t, a, b, scale, seed):
    """Book spines along s (each about ``scale`` metres wide) of varied colour and height; t is height."""
    warp = value_noise(s / scale * 0.3, torch.zeros_like(s), seed)
    index = torch.floor(s / scale + warp).long()
    hue = _hash(index, torch.zeros_like(index), seed)
    sat = 0.35 + 0.5 * _hash(index, torch.ones_like(index), seed)
    val = 0.25 + 0.6 * _hash(index, torch.full_like(index, 2), seed)
    spine = hsv_to_rgb(torch.stack([hue, sat, val], dim=-1))
    height = 0.18 + 0.12 * _hash(index, torch.full_like(index, 3), seed)
    gap = (t > height) | (_hash(index, torch.full_like(index, 4), seed) > 0.93)
    return torch.where(gap[:, None], b, spine)


def _metal(s, t, a, b, scale, seed):
    brushed = value_noise(s * 3.0, t / scale, seed)
    return a * (0.85 + 0.2 * brushed)[:, None]


def _carpet(s, t, a, b, scale, seed):
    fibre = _hash(torch.floor(s / scale).long(), torch.floor(t / scale).long(), seed)
    mottle = value_noise(s * 3.0, t * 3.0, seed + 1, octaves=2)
    return a * (0.8 + 0.15 * fibre + 0.15 * mottle)[:, None]


_SHADERS = (
    _plain,
    _wood,
    _fabric,
    _tiles,
    _planks,
    _brick,
    _stripes,
    _leaves,
    _stone,
    _books,
    _metal,
    _carpet,
)


def shade_texture(
    kind: torch.Tensor,
    s: torch.Tensor,
    t: torch.Tensor,
    colour_a: torch.Tensor,
    colour_b: torch.Tensor,
    scale: torch.Tensor,
    seed: torch.Tensor,
) -> torch.Tensor:
    """Albedo of surface points from their materials.

    Args:
        kind: ``(M,)`` long texture kind (index into :data:`TEXTURES`).
        s: ``(M,)`` first surface coordinate in metres (along the grain / shelf; horizontal where possible).
        t: ``(M,)`` second surface coordinate in metres (across the grain; height on vertical faces).
        colour_a: ``(M, 3)`` main colour in [0, 1].
        colour_b: ``(M, 3)`` secondary colour in [0, 1].
        scale: ``(M,)`` texture period in metres.
        seed: ``(M,)`` long noise seed.

    Returns:
        ``(M, 3)`` albedo in [0, 1].
    """
    albedo = torch.zeros_like(colour_a)
    for index, shader in enumerate(_SHADERS):
        mask = kind == index
        if bool(mask.any()):
            albedo[mask] = shader(s[mask], t[mask], colour_a[mask], colour_b[mask], scale[mask], seed[mask])
    return albedo.clamp(0.0, 1.0)
