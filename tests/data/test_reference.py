"""SMNet's split lists and whole-floor map geometry ship inside the package."""

from __future__ import annotations

import pytest

from t4m.data.reference import floor_map, floor_maps, scene_splits


def test_scene_splits_are_disjoint_and_sized() -> None:
    splits = scene_splits()
    assert {k: len(v) for k, v in splits.items()} == {"train": 102, "val": 16, "test": 28}
    assert not set(splits["train"]) & set(splits["test"])
    assert not set(splits["val"]) & set(splits["test"])


def test_floor_map_geometry() -> None:
    floor = floor_map("JF19kD82Mey_1")
    assert (floor.width, floor.height) == (1094, 569)
    assert floor.world_shift == pytest.approx((-4.88678, 0.0, -2.29368))
    assert len(floor_maps()) == 89
    upper = floor_map("5q7pvUzZiYa_2")  # SMNet's y_min_value: the lowest labelled point, here an upper level
    assert upper.y_min == pytest.approx(3.185058832168579, abs=1e-12)


def test_unknown_scene_names_valid_ones() -> None:
    with pytest.raises(KeyError, match="scenes have one"):
        floor_map("nope_0")
