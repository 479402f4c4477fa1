"""Matterport3D readers: the .house parser, SMNet's label rule, level scenes, file errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from t4m.constants import CLASS_NAMES
from t4m.render import MeshFileError, load_house, object_label, read_house
from t4m.render.mesh import load_semantic_ply

HOUSE = """ASCII 1.1
H test_house  a  0 0 0 0 0 5 4 3 0 2  0 0 0 0 0  -1 -2 -0.5 9 8 7  0 0 0 0 0
L 0 2 -  1 2 1  -1 -2 -0.5  9 8 3  0 0 0 0 0
L 1 1 -  1 2 5  -1 -2 3.5  9 8 7  0 0 0 0 0
R 0 0 0 0 b  1 2 1  0 0 0  4 4 3  3.0 0 0 0 0
R 1 0 0 0 k  5 2 1  4 0 0  8 4 3  3.0 0 0 0 0
R 2 1 0 0 l  1 2 5  0 0 4  4 4 7  3.0 0 0 0 0
C 0 3 kitchen#cabinet 7 cabinet 0 0 0 0 0
C 1 9 chest_of_drawers 36 furniture 0 0 0 0 0
C 2 12 washing#machine 37 appliances 0 0 0 0 0
C 3 7 sink 37 appliances 0 0 0 0 0
O 0 0 0  1 2 0.5  1 0 0  0 1 0  0.5 0.5 0.5 0 0 0 0 0 0 0 0
O 1 1 1  5 2 0.5  1 0 0  0 1 0  0.4 0.3 0.5 0 0 0 0 0 0 0 0
O 2 1 2  6 2 0.5  1 0 0  0 1 0  0.3 0.3 0.4 0 0 0 0 0 0 0 0
O 3 1 -1  7 3 1.0  1 0 0  0 1 0  0.2 0.2 0.2 0 0 0 0 0 0 0 0
O 4 2 3  2 1 4.5  1 0 0  0 1 0  0.3 0.3 0.2 0 0 0 0 0 0 0 0
E 0 0 1 0.5  1 2 0.5  0 0 0 2 2 2  0 0 0 0 0
"""


def test_house_parser_rotates_and_reads_every_record(tmp_path: Path) -> None:
    path = tmp_path / "test_house.house"
    path.write_text(HOUSE)
    house = read_house(path)
    assert sorted(house.levels) == [0, 1] and sorted(house.regions) == [0, 1, 2]
    level = house.levels[1]
    np.testing.assert_allclose(level.centre, [1, 5, -2])  # (x, y, z)_habitat = (x, z, -y)_file
    np.testing.assert_allclose(level.box[0], [-1, 3.5, -8])  # extents in absolute value after rotation
    np.testing.assert_allclose(level.box[1], [9, 7, 2])
    assert [house.regions[i].level for i in range(3)] == [0, 0, 1] and house.regions[1].label == "k"
    assert house.categories[0].raw_name == "kitchen cabinet"
    assert house.categories[2].raw_name == "washing machine"
    assert house.categories[1].mpcat40_name == "furniture" and house.categories[1].mpcat40_index == 36
    assert house.objects[3].category == -1 and house.objects[3].region == 1
    np.testing.assert_allclose(house.objects[0].centre, [1, 0.5, -2])
    assert [house.object_level(i) for i in range(5)] == [0, 0, 0, 0, 1] and house.object_level(9) is None


def test_smnet_label_rule(tmp_path: Path) -> None:
    path = tmp_path / "test_house.house"
    path.write_text(HOUSE)
    house = read_house(path)
    labels = [object_label(house.categories.get(house.objects[i].category)) for i in range(5)]
    names = [CLASS_NAMES[label] for label in labels]
    # mpcat40 name; furniture / appliances take the raw name (a washing machine is no t4m label)
    assert names == ["cabinet", "chest_of_drawers", "void", "void", "sink"]


def test_level_scenes_label_only_their_objects(mp3d_export, tmp_path: Path) -> None:
    root, exported = mp3d_export
    house = load_house(root, "synth0000")
    level0, level1 = house.level_labels(0), house.level_labels(1)
    on_level0 = np.unique(exported[0].box_object)
    on_level1 = np.unique(exported[1].box_object)
    assert (level1[on_level0] == 0).all() and (level0[on_level1] == 0).all()
    assert (level0[on_level0] > 0).any() and (level1[on_level1] > 0).any()
    for level, scene in enumerate(exported):  # every labelled box gets its label on its own level
        labels = house.level_labels(level)[scene.box_object]
        assert np.array_equal(labels, scene.scene.label.numpy())
    with pytest.raises(KeyError, match="no level 5"):
        house.scene(5)


def test_missing_and_corrupt_files_name_file_and_scene(mp3d_export, tmp_path: Path) -> None:
    root, _ = mp3d_export
    with pytest.raises(MeshFileError, match=r"scene nohouse: house file not found: .*nohouse.house"):
        load_house(root, "nohouse")
    bad = tmp_path / "bad_semantic.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n")
    with pytest.raises(MeshFileError, match=r"scene s1: .*bad_semantic.ply"):
        load_semantic_ply(bad, "s1")
    (tmp_path / "x.house").write_text("not a house\n")
    with pytest.raises(MeshFileError, match=r"ASCII 1\.1"):
        read_house(tmp_path / "x.house", "s2")
