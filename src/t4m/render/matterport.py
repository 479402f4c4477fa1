"""Matterport3D scenes from Habitat's per-house release: ``{house}.glb``, ``{house}_semantic.ply``,
``{house}.house`` (docs/data.md).

- :func:`read_house` parses the ``.house`` file's ``L`` (levels), ``R`` (regions), ``C`` (categories, ``#``
  for a space) and ``O`` (objects) records, positions and boxes rotated to Habitat coordinates;
- :func:`object_label` is SMNet's rule: the mpcat40 name, or the raw category name for ``appliances`` and
  ``furniture``, looked up in t4m's twelve labels;
- :func:`load_house` reads the three files once; :meth:`MatterportHouse.scene` gives scene
  ``{house}_{level}``: the whole house mesh (as Habitat rendered it) with the labels of that level's objects
  only (every other object, and faces without one, are void).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from t4m.constants import CLASS_NAMES
from t4m.render.mesh import (
    AppearanceMesh,
    MeshFileError,
    MeshScene,
    SemanticMesh,
    habitat_from_file,
    load_appearance,
    load_semantic_ply,
    match_faces,
)

__all__ = [
    "HouseCategory",
    "HouseFile",
    "HouseLevel",
    "HouseObject",
    "HouseRegion",
    "MatterportHouse",
    "house_files",
    "label_of_name",
    "load_house",
    "object_label",
    "read_house",
]

RAW_NAME_CATEGORIES = ("appliances", "furniture")
"""mpcat40 names for which SMNet's rule takes the raw category name instead."""


@dataclass(frozen=True)
class HouseLevel:
    """An ``L`` record: ``index``, ``centre`` (3,) and ``box`` ``(lo (3,), hi (3,))``, Habitat metres."""

    index: int
    centre: np.ndarray
    box: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class HouseRegion:
    """An ``R`` record: ``index``, its ``level``, ``label`` (room type code) and ``box`` (Habitat)."""

    index: int
    level: int
    label: str
    box: tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class HouseCategory:
    """A ``C`` record: ``index``, ``raw_name`` (category_mapping_name, ``#`` read as a space),
    ``mpcat40_index`` and ``mpcat40_name``."""

    index: int
    raw_name: str
    mpcat40_index: int
    mpcat40_name: str


@dataclass(frozen=True)
class HouseObject:
    """An ``O`` record: ``index``, ``region`` and ``category`` (-1: none), ``centre`` (3,) Habitat metres."""

    index: int
    region: int
    category: int
    centre: np.ndarray


@dataclass(frozen=True)
class HouseFile:
    """A parsed ``.house`` file (records by index)."""

    levels: dict[int, HouseLevel]
    regions: dict[int, HouseRegion]
    categories: dict[int, HouseCategory]
    objects: dict[int, HouseObject]

    def object_level(self, index: int) -> int | None:
        """Level of object ``index`` (its region's), None when the object or its region is unknown."""
        obj = self.objects.get(index)
        region = self.regions.get(obj.region) if obj is not None else None
        return region.level if region is not None else None


def _box(values: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Habitat box of file-frame ``xlo ylo zlo xhi yhi zhi``: corners rotated, extents in absolute value."""
    a, b = habitat_from_file(np.asarray(values[:3], float)), habitat_from_file(np.asarray(values[3:6], float))
    return np.minimum(a, b), np.maximum(a, b)


def read_house(path: str | Path, scene: str = "") -> HouseFile:
    """Parse a ``.house`` file (``ASCII 1.1``; one record a line, fields separated by spaces).

    Records other than ``L``, ``R``, ``C`` and ``O`` are skipped. Positions and boxes are rotated to
    Habitat coordinates.

    Raises:
        MeshFileError: missing file, wrong first line, or a malformed record (the line is named).
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"scene {scene}: house file not found: {path}")
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as err:
        raise MeshFileError(f"scene {scene}: cannot read {path}: {err}") from err
    if not lines or not lines[0].startswith("ASCII"):
        raise MeshFileError(f"scene {scene}: {path} is not a .house file (first line must be 'ASCII 1.1')")
    levels, regions, categories, objects = {}, {}, {}, {}
    for number, line in enumerate(lines[1:], start=2):
        fields = line.split()
        if not fields or fields[0] not in "LRCO" or len(fields[0]) != 1:
            continue
        try:
            kind = fields[0]
            if kind == "L":
                index = int(fields[1])
                levels[index] = HouseLevel(
                    index, habitat_from_file(np.asarray(fields[4:7], float)), _box(fields[7:13])
                )
            elif kind == "R":
                index = int(fields[1])
                regions[index] = HouseRegion(index, int(fields[2]), fields[5], _box(fields[9:15]))
            elif kind == "C":
                index = int(fields[1])
                raw, mp_name = fields[3].replace("#", " "), fields[5].replace("#", " ")
                categories[index] = HouseCategory(index, raw, int(fields[4]), mp_name)
            else:
                index = int(fields[1])
                centre = habitat_from_file(np.asarray(fields[4:7], float))
                objects[index] = HouseObject(index, int(fields[2]), int(fields[3]), centre)
        except (IndexError, ValueError) as err:
            raise MeshFileError(
                f"scene {scene}: {path} line {number}: malformed {fields[0]} record: {err}"
            ) from err
    return HouseFile(levels, regions, categories, objects)


def label_of_name(name: str) -> int:
    """t4m label of a category name: 1 + its position among the twelve labels, else 0 (void)."""
    name = name.strip().lower().replace(" ", "_")
    return CLASS_NAMES.index(name) if name in CLASS_NAMES[1:] else 0


def object_label(category: HouseCategory | None) -> int:
    """SMNet's label of an object's category: the mpcat40 name, or for ``appliances`` / ``furniture`` the raw
    category name, looked up with :func:`label_of_name`; no category -> void."""
    if category is None:
        return 0
    name = category.mpcat40_name
    if name.strip().lower() in RAW_NAME_CATEGORIES:
        name = category.raw_name
    return label_of_name(name)


def house_files(root: str | Path, house: str) -> dict[str, Path]:
    """``glb``, ``semantic`` and ``house`` paths of a house in a Habitat-format Matterport3D folder."""
    folder = Path(root) / house
    return {
        "glb": folder / f"{house}.glb",
        "semantic": folder / f"{house}_semantic.ply",
        "house": folder / f"{house}.house",
    }


@dataclass(frozen=True)
class MatterportHouse:
    """One house, read once: its meshes and ``.house`` records.

    Attributes:
        name: house id.
        appearance: the ``.glb`` mesh.
        semantic: the ``_semantic.ply`` mesh.
        house: the ``.house`` records.
        face_object: object id of every appearance face when both meshes are the same triangles, else None.
    """

    name: str
    appearance: AppearanceMesh
    semantic: SemanticMesh
    house: HouseFile
    face_object: np.ndarray | None

    def level_labels(self, level: int) -> np.ndarray:
        """``(M,)`` int64 label of every object id: SMNet's rule for the level's objects, 0 for the others."""
        largest = max([*self.house.objects, int(self.semantic.face_object.max(initial=-1))], default=-1)
        labels = np.zeros(largest + 1, dtype=np.int64)
        for index, obj in self.house.objects.items():
            if self.house.object_level(index) == level:
                labels[index] = object_label(self.house.categories.get(obj.category))
        return labels

    def scene(self, level: int) -> MeshScene:
        """Scene ``{house}_{level}``: the whole house, labels of the level's objects only."""
        if level not in self.house.levels:
            raise KeyError(
                f"house {self.name} has no level {level}; its levels are {sorted(self.house.levels)}"
            )
        return MeshScene(
            name=f"{self.name}_{level}",
            appearance=self.appearance,
            semantic=self.semantic,
            object_label=self.level_labels(level),
            face_object=self.face_object,
        )

    def level_dims(self, level: int) -> dict[str, list[float]]:
        """``houses_dim.json``-style ``center`` and ``sizes`` (Habitat metres) of a level's ``L`` box."""
        lo, hi = self.house.levels[level].box
        return {"center": ((lo + hi) / 2).tolist(), "sizes": (hi - lo).tolist()}


def load_house(root: str | Path, house: str, files: Mapping[str, Path] | None = None) -> MatterportHouse:
    """Read a house of a Habitat-format Matterport3D folder (``{root}/{house}/{house}.glb`` etc.).

    Raises:
        MeshFileError: a missing or unreadable file (naming it and the house).
    """
    paths = dict(files) if files is not None else house_files(root, house)
    records = read_house(paths["house"], house)
    appearance = load_appearance(paths["glb"], house)
    semantic = load_semantic_ply(paths["semantic"], house)
    return MatterportHouse(house, appearance, semantic, records, match_faces(appearance, semantic))
