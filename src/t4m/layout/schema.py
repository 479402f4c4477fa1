"""Every HDF5 dataset of the layout, declared once: key, shape, dtype, unit and what ``t4m-data check`` tests.

The writers (:mod:`t4m.layout.frames`, :mod:`t4m.layout.writer`, :mod:`t4m.layout.floors`) store each field
with its declared dtype, the readers (:mod:`t4m.data`) read it by its key, and ``t4m-data check``
(:mod:`t4m.data.validate`) validates a file against its :class:`Record` generically; docs/data.md's tables
list the same fields (a test holds them equal). Adding a field to a record is one edit here.

Shapes are tuples of fixed sizes and symbols: ``T`` frames of a crop or tour, ``H x W`` image pixels (floor
cells in the floor records), ``Hm x Wm`` crop map cells, ``N`` crops of the dataset. A symbol names the same
size in every field of one file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from t4m.layout.names import (
    CROPS_DIR,
    FLOOR_SEMMAP_DIR,
    MAXH_PREFIX,
    OBSERVED_DIR,
    SEMMAP_FILE,
    TOURS_DIR,
)

__all__ = [
    "CROP",
    "CROP_MAPS",
    "DEPTH",
    "FLOOR",
    "FLOOR_MASK",
    "FLOOR_OBSERVED",
    "FRAME_FIELDS",
    "INTRINSICS",
    "MAP_HEIGHTS",
    "MAP_INSTANCE",
    "MAP_SEMANTIC",
    "MAP_WORLD_SHIFT",
    "MASKS_OUTLIERS",
    "MAXH",
    "MAXH_INDICES",
    "MAXH_OUTLIERS",
    "OBSERVED_MAP",
    "OBSERVED_MASKS",
    "PREDICTED_SEMMAP",
    "PREDICTION",
    "PROJECTION_INDICES",
    "RECORDS",
    "RGB",
    "SEMANTIC",
    "SEMANTIC_MAPS",
    "SENSOR_POSITIONS",
    "SENSOR_ROTATIONS",
    "TOUR",
    "VALUE_RULES",
    "Field",
    "Record",
]

VALUE_RULES = {
    "": "none",
    "read": "every frame is readable",
    "depth": "finite, in [0, 1] (z-depth / 10 m)",
    "labels": "labels in [0, NUM_CLASSES)",
    "binary": "0 or 1 where stored as integers",
    "index": "in [-1, 2**31 - 1)",
    "finite": "finite",
    "rotation": "finite unit quaternions",
}
"""The value tests a :class:`Field` may ask of ``t4m-data check`` (rule -> what it holds)."""

_KIND_NAMES = {"f": "a float type", "iu": "an integer type", "fiu": "a number type", "biu": "bool"}


@dataclass(frozen=True)
class Field:
    """One dataset of a file (or one entry of a batch).

    Attributes:
        key: HDF5 dataset name (or batch key).
        shape: fixed sizes and symbols (module docstring), e.g. ``("T", "H", "W", 3)``.
        dtype: numpy dtype name the writers store (``"uint8"``, ``"float32"``, ...).
        unit: physical unit or value meaning (``"m"``, ``"label"``, ``"px"``, ...).
        doc: what it holds, one line.
        required: readers need it (``t4m-data check`` reports it missing); else read when present.
        accepts: dtype kinds readers accept (numpy ``dtype.kind`` letters; ``""``: exactly ``dtype``).
        values: the value test of ``t4m-data check``, a key of :data:`VALUE_RULES`.
    """

    key: str
    shape: tuple[int | str, ...]
    dtype: str
    unit: str
    doc: str
    required: bool = True
    accepts: str = ""
    values: str = ""

    def __post_init__(self) -> None:
        if self.values not in VALUE_RULES:
            raise ValueError(
                f"field {self.key!r}: unknown value rule {self.values!r}, one of {list(VALUE_RULES)}"
            )

    @property
    def shape_text(self) -> str:
        """The shape as the docs and error messages write it, e.g. ``(T, H, W, 3)`` or ``(3,)``."""
        inner = ", ".join(str(s) for s in self.shape)
        return f"({inner},)" if len(self.shape) == 1 else f"({inner})"

    @property
    def dtype_text(self) -> str:
        """The dtypes readers accept, in words (``uint8``, ``a float type``, ...)."""
        return _KIND_NAMES.get(self.accepts, self.dtype) if self.accepts else self.dtype

    def fits_shape(self, shape: tuple[int, ...]) -> bool:
        """Whether ``shape`` has this field's rank and its fixed sizes (symbols match any size)."""
        return len(shape) == len(self.shape) and all(
            isinstance(want, str) or want == got for want, got in zip(self.shape, shape, strict=True)
        )

    def fits_dtype(self, dtype: np.dtype) -> bool:
        """Whether readers accept ``dtype`` for this field."""
        return dtype.kind in self.accepts if self.accepts else dtype == np.dtype(self.dtype)

    def sizes(self, shape: tuple[int, ...]) -> dict[str, int]:
        """``{symbol: size}`` of a shape that :meth:`fits_shape` (compound ones, ``Hm * Wm``, left out)."""
        return {s: n for s, n in zip(self.shape, shape, strict=True) if isinstance(s, str) and s.isalnum()}

    def stored(self, array: object) -> np.ndarray:
        """``array`` as the writers store it: a numpy array of the declared dtype."""
        return np.asarray(array).astype(self.dtype, copy=False)


@dataclass(frozen=True)
class Record:
    """The datasets of one kind of file.

    Attributes:
        name: what the file is, for messages (``"crop"``, ``"tour"``, ...).
        path: its place under the dataset folder (docs/data.md), e.g. ``smnet_training_data/{env}_{k}.h5``.
        fields: its datasets, in the order they are written and checked.
    """

    name: str
    path: str
    fields: tuple[Field, ...]

    def __iter__(self) -> Iterator[Field]:
        return iter(self.fields)

    def __getitem__(self, key: str) -> Field:
        for field in self.fields:
            if field.key == key:
                return field
        raise KeyError(f"the {self.name} record has no field {key!r}; it has {list(self.keys)}")

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(f.key for f in self.fields)

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(f.key for f in self.fields if f.required)


# -- per-frame datasets of crops and tours -----------------------------------------------------------------

RGB = Field("rgb", ("T", "H", "W", 3), "uint8", "0-255", "RGB images (SMNet: 480 x 640)", values="read")
DEPTH = Field(
    "depth",
    ("T", "H", "W"),
    "float32",
    "10 m",
    "z-depth divided by 10 m, in [0, 1]; 0 = no depth",
    accepts="f",
    values="depth",
)
SENSOR_POSITIONS = Field(
    "sensor_positions",
    ("T", 3),
    "float32",
    "m",
    "camera positions, world (y-up)",
    accepts="f",
    values="finite",
)
SENSOR_ROTATIONS = Field(
    "sensor_rotations",
    ("T", 4),
    "float32",
    "quaternion",
    "camera rotations, unit quaternions (x, y, z, w) of an OpenGL-style camera",
    accepts="f",
    values="rotation",
)
SEMANTIC = Field(
    "semantic",
    ("T", "H", "W"),
    "uint8",
    "label",
    "per-pixel labels (t4m's extension)",
    required=False,
    accepts="iu",
    values="labels",
)
INTRINSICS = Field(
    "intrinsics",
    (3, 3),
    "float32",
    "px",
    "pinhole matrix; absent: SMNet's preset for H x W (t4m's extension)",
    required=False,
    accepts="fiu",
    values="finite",
)
MAP_WORLD_SHIFT = Field(
    "map_world_shift",
    (3,),
    "float64",
    "m",
    "world position of crop cell (0, 0) (t4m's extension)",
    required=False,
    accepts="fiu",
    values="finite",
)
PROJECTION_INDICES = Field(
    "projection_indices",
    ("T", "H", "W", 3),
    "float32",
    "m",
    "world point of every pixel",
    required=False,
    accepts="fiu",
)
MASKS_OUTLIERS = Field(
    "masks_outliers",
    ("T", "H", "W"),
    "bool",
    "mask",
    "outlier pixels (t4m writes the pixels without depth)",
    required=False,
    accepts="biu",
)

# -- precomputed projection, ground truth --------------------------------------------------------------------

MAXH_INDICES = Field(
    "indices",
    ("T", "Hm * Wm"),
    "int32",
    "rank",
    "per frame and crop cell, the max-height winner's rank among the frame's inlier pixels, -1 none",
    accepts="iu",
    values="index",
)
MAXH_OUTLIERS = Field(
    "masks_outliers",
    ("T", "H", "W"),
    "bool",
    "mask",
    "outlier pixels (no depth, off the crop, above the ceiling)",
    required=False,
    accepts="biu",
)
SEMANTIC_MAPS = Field(
    "semantic_maps",
    ("N", "Hm", "Wm"),
    "int32",
    "label",
    "labels of every crop's map window",
    accepts="iu",
    values="labels",
)
OBSERVED_MASKS = Field(
    "observed_masks",
    ("N", "Hm", "Wm"),
    "bool",
    "mask",
    "cells some frame of the crop observes",
    accepts="biu",
    values="binary",
)
MAP_SEMANTIC = Field(
    "map_semantic", ("H", "W"), "int32", "label", "label of every floor cell", accepts="iu", values="labels"
)
MAP_INSTANCE = Field(
    "map_instance",
    ("H", "W"),
    "int32",
    "object id",
    "t4m's builders: object id of the cell's highest point, -1 none",
    required=False,
    accepts="iu",
)
MAP_HEIGHTS = Field(
    "map_heights",
    ("H", "W"),
    "float32",
    "m",
    "t4m's builders: y - y_min_value + 1 of the cell's highest point (SMNet's rule), 0 where none",
    required=False,
    accepts="f",
)
FLOOR_MASK = Field(
    "mask",
    ("H", "W"),
    "bool",
    "mask",
    "t4m's builders: some point fell in the cell",
    required=False,
    accepts="biu",
    values="binary",
)
OBSERVED_MAP = Field(
    "observed_map",
    ("H", "W"),
    "bool",
    "mask",
    "the floor cells the scene's test tour observes",
    accepts="biu",
    values="binary",
)

PREDICTED_SEMMAP = Field(
    "semmap", ("H", "W"), "uint8", "label", "t4m-eval: predicted label of every floor cell", values="labels"
)

FRAME_FIELDS = (RGB, DEPTH, SENSOR_POSITIONS, SENSOR_ROTATIONS, SEMANTIC, INTRINSICS)
"""The per-frame datasets crops and tours share (:func:`t4m.layout.read_frames` reads them)."""

CROP = Record(
    "crop",
    f"{CROPS_DIR}/{{env}}_{{k}}.h5",
    (*FRAME_FIELDS, MAP_WORLD_SHIFT, PROJECTION_INDICES, MASKS_OUTLIERS),
)
"""A training crop: ``T`` consecutive frames and its sensor states."""
TOUR = Record("tour", f"{TOURS_DIR}/{{env}}.h5", FRAME_FIELDS)
"""A scene's whole-floor test tour (t4m's addition): a crop's per-frame datasets over every tour frame."""
MAXH = Record("maxH file", f"{MAXH_PREFIX}{{split}}/{{env}}_{{k}}.h5", (MAXH_INDICES, MAXH_OUTLIERS))
"""A crop's precomputed projection (SMNet's maxH indices)."""
CROP_MAPS = Record("crop ground truth", SEMMAP_FILE, (SEMANTIC_MAPS, OBSERVED_MASKS))
"""Every crop's ground truth; row ``i`` belongs to entry ``i`` of ``smnet_training_data_semmap.json``."""
FLOOR = Record(
    "floor ground truth",
    f"{FLOOR_SEMMAP_DIR}/{{env}}.h5",
    (MAP_SEMANTIC, MAP_INSTANCE, MAP_HEIGHTS, FLOOR_MASK),
)
"""A scene's whole-floor ground truth on its floor map (``semmap_GT_info.json``)."""
FLOOR_OBSERVED = Record("floor observed cells", f"{OBSERVED_DIR}/{{env}}.h5", (OBSERVED_MAP,))
"""The floor cells a scene's test tour observes."""

RECORDS = (CROP, TOUR, MAXH, CROP_MAPS, FLOOR, FLOOR_OBSERVED)

PREDICTION = Record("floor prediction", f"{FLOOR_SEMMAP_DIR}/{{env}}.h5", (PREDICTED_SEMMAP, OBSERVED_MAP))
"""A scene's predicted floor map, as ``t4m-eval`` writes it under its output folder (not a dataset file)."""
"""Every HDF5 record of the layout."""
