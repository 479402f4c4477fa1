"""Scenes: every category appears, furniture never interpenetrates, generation is deterministic."""

from __future__ import annotations

import torch

from t4m.constants import CLASS_NAMES, NUM_CLASSES
from t4m.world import generate_scene
from t4m.world.furniture import BUILDERS, build_chair, build_plant, build_table, rotate_parts


def test_every_category_appears_over_a_few_scenes(scenes) -> None:
    seen = set()
    for scene in scenes[:3]:
        seen |= set(scene.label.tolist())
    assert seen == set(range(NUM_CLASSES)), [CLASS_NAMES[i] for i in set(range(NUM_CLASSES)) - seen]


def test_each_scene_holds_most_categories(scenes) -> None:
    for scene in scenes:
        assert len(set(scene.label.tolist()) - {0}) >= 8


def test_boxes_of_different_objects_do_not_interpenetrate(scenes) -> None:
    for scene in scenes:
        lo, hi, owner = scene.lo, scene.hi, scene.object_id
        overlap = (torch.minimum(hi[:, None], hi[None]) - torch.maximum(lo[:, None], lo[None])).clamp_min(0)
        volume = overlap.prod(dim=-1)
        furniture = owner >= 0
        different = (owner[:, None] != owner[None]) & furniture[:, None] & furniture[None]
        assert float(volume[different].max()) < 1e-9
        # Furniture stays inside the walls (structure boxes are owner -1 and include the walls).
        walls = (owner < 0) & (scene.hi[:, 1] - scene.lo[:, 1] > 2.0)
        against_walls = volume[furniture][:, walls]
        assert float(against_walls.max()) < 1e-9


def test_generation_is_deterministic_and_seed_dependent() -> None:
    a = generate_scene(torch.Generator().manual_seed(5))
    b = generate_scene(torch.Generator().manual_seed(5))
    c = generate_scene(torch.Generator().manual_seed(6))
    for field in ("lo", "hi", "label", "kind", "colour_a", "seed", "walkable"):
        assert torch.equal(getattr(a, field), getattr(b, field))
    assert a.lo.shape != c.lo.shape or not torch.equal(a.lo, c.lo)


def test_objects_are_built_from_several_boxes_of_typical_height() -> None:
    g = torch.Generator().manual_seed(0)
    heights = {"bed": (0.9, 1.5), "counter": (0.85, 1.4), "shelving": (0.9, 2.1), "fireplace": (1.0, 1.3)}
    for name, builder in BUILDERS.items():
        furniture = builder(g)
        assert len(furniture.parts) >= 4, name
        top = max(p.hi[1] for p in furniture.parts)
        low, high = heights.get(name, (0.5, 2.2))
        assert low <= top <= high, (name, top)
        xs = [v for p in furniture.parts for v in (p.lo[0], p.hi[0])]
        zs = [v for p in furniture.parts for v in (p.lo[2], p.hi[2])]
        assert min(xs) >= -furniture.width / 2 - 1e-6 and max(xs) <= furniture.width / 2 + 1e-6, name
        assert min(zs) >= -furniture.depth / 2 - 1e-6 and max(zs) <= furniture.depth / 2 + 1e-6, name
    assert (
        len(build_table(g).parts) == 5 and len(build_chair(g).parts) >= 6 and len(build_plant(g).parts) >= 6
    )


def test_rotate_parts_quarter_turn_maps_front_to_plus_x() -> None:
    part = build_chair(torch.Generator().manual_seed(1)).parts[0]
    front = part.hi[2]
    turned = rotate_parts([part], 1, 1.0, 2.0)[0]
    assert abs(turned.hi[0] - (front + 1.0)) < 1e-9
    assert turned.lo[1] == part.lo[1] and turned.hi[1] == part.hi[1]
