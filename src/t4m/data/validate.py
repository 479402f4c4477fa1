"""Validation of a dataset folder in the SMNet / Trans4Map layout (docs/data.md), behind ``t4m-data check``.

Each HDF5 file is checked against its declared record (:mod:`t4m.layout.schema`): required datasets,
shapes, dtypes, the record's value rules, and sizes its datasets share (frames, image and map sizes); the
checks across files (rows against the index, crops against their floors) are written out here.

:func:`check_dataset` reports every problem it finds, each with the file it concerns (relative to the
dataset root), and never stops at the first: missing files (crops listed in ``splits.json`` or the semmap
json but absent, a missing semmap h5 or json), wrong shapes or dtypes, NaN, negative or un-normalised
depth, labels outside ``[0, 13)``, frame counts or image sizes that disagree within a crop, quaternions that
are not unit (so the pose is not a rigid motion), non-finite poses, and unreadable (corrupt) files.

Large arrays are read one frame (or one map row) at a time, so a 20 x 480 x 640 crop never sits in memory
whole. Optional parts are checked when present: t4m's extensions (``semantic``, ``intrinsics``,
``map_world_shift``), SMNet's ``projection_indices`` / ``masks_outliers``, the maxH-index folders
``smnet_training_data_maxHIndices_{split}/``, whole-floor ``semmap/{env}.h5`` and ``observed_masks/{env}.h5``
(their size against ``semmap_GT_info.json``), whole-floor tours ``tours/{env}.h5`` (the per-frame datasets
of a crop), ``info_training_data_crops.json`` (each crop's place in its floor map: crops without a stored
``map_world_shift`` need one), ``envs_splits.json`` and ``semmap_GT_info.json`` at the root, and the json
files of ``reference-data/``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from t4m.constants import NUM_CLASSES
from t4m.data.reference import parse_floor_maps, parse_scene_splits
from t4m.layout import (
    CROP,
    CROP_INFO_FILE,
    CROP_MAPS,
    CROP_SPLITS_FILE,
    CROPS_DIR,
    FLOOR,
    FLOOR_INFO_FILE,
    FLOOR_OBSERVED,
    FLOOR_SEMMAP_DIR,
    MAXH,
    MAXH_PREFIX,
    OBSERVED_DIR,
    QUATERNION_TOLERANCE,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    SPLITS_INFO_FILE,
    TOUR,
    TOURS_DIR,
    Field,
    Record,
)
from t4m.layout.schema import MAP_WORLD_SHIFT, MAXH_INDICES, SEMANTIC_MAPS

__all__ = ["Problem", "check_dataset", "summarise"]

MAX_LISTED = 5
"""Frames or rows named in one message; the rest are counted."""


@dataclass(frozen=True)
class Problem:
    """One problem of a dataset: the file it concerns (relative to the root) and what is wrong."""

    file: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.message}"


def _listing(items: list[int], what: str = "frames") -> str:
    shown = ", ".join(str(i) for i in items[:MAX_LISTED])
    more = f" and {len(items) - MAX_LISTED} more" if len(items) > MAX_LISTED else ""
    return f"{what} {shown}{more}"


class _Checker:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.problems: list[Problem] = []

    def name(self, path: Path) -> str:
        try:
            return path.relative_to(self.root).as_posix()
        except ValueError:
            return str(path)

    def add(self, path: Path, message: str) -> None:
        self.problems.append(Problem(self.name(path), message))

    # -- small helpers -------------------------------------------------------------------------------

    def read_json(self, path: Path, required: bool) -> object | None:
        if not path.exists():
            if required:
                self.add(path, "missing")
            return None
        try:
            return json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            self.add(path, f"unreadable JSON: {err}")
            return None

    def dataset(self, f: h5py.File, path: Path, key: str, required: bool = True) -> h5py.Dataset | None:
        if key not in f:
            if required:
                self.add(path, f"no '{key}' dataset")
            return None
        try:
            item = f[key]
        except (OSError, KeyError, RuntimeError) as err:
            self.add(path, f"'{key}' is unreadable: {err}")
            return None
        if not isinstance(item, h5py.Dataset):
            self.add(path, f"'{key}' is not a dataset")
            return None
        return item

    def shape(self, path: Path, ds: h5py.Dataset, expected: str, ok: bool) -> bool:
        if not ok:
            self.add(path, f"'{ds.name.lstrip('/')}' has shape {ds.shape}, expected {expected}")
        return ok

    def dtype(self, path: Path, ds: h5py.Dataset, kinds: str, expected: str) -> bool:
        ok = ds.dtype.kind in kinds
        if not ok:
            self.add(path, f"'{ds.name.lstrip('/')}' has dtype {ds.dtype}, expected {expected}")
        return ok

    def scan(
        self, path: Path, ds: h5py.Dataset, test: Callable[[np.ndarray], str | None], what: str = "frames"
    ) -> dict[str, list[int]]:
        """Apply ``test`` to each row ``ds[i]``; group the rows by the message it returns (None = fine).
        A row that cannot be read is reported at once."""
        found: dict[str, list[int]] = {}
        unreadable: list[int] = []
        error = ""
        for i in range(ds.shape[0] if ds.ndim else 0):
            try:
                row = ds[i]
            except (OSError, ValueError, RuntimeError) as err:
                unreadable.append(i)
                error = str(err)
                continue
            message = test(np.asarray(row))
            if message:
                found.setdefault(message, []).append(i)
        if unreadable:
            self.add(path, f"'{ds.name.lstrip('/')}' is unreadable in {_listing(unreadable, what)}: {error}")
        return found

    def report_scan(self, path: Path, key: str, found: dict[str, list[int]], what: str = "frames") -> None:
        for message, rows in found.items():
            self.add(path, f"'{key}' {message} in {_listing(rows, what)}")


def _label_test(low: int = 0, high: int = NUM_CLASSES) -> Callable[[np.ndarray], str | None]:
    def test(row: np.ndarray) -> str | None:
        if row.size and (row.min() < low or row.max() >= high):
            return f"holds labels outside [{low}, {high})"
        return None

    return test


def _depth_test(row: np.ndarray) -> str | None:
    messages = []
    if np.isnan(row).any():
        messages.append("NaN")
    finite = row[np.isfinite(row)]
    if np.isinf(row).any():
        messages.append("infinite")
    if finite.size and finite.min() < 0:
        messages.append("negative")
    if finite.size and finite.max() > 1:
        messages.append("above 1 (depth must be normalised by Habitat's 10 m)")
    return f"holds {' and '.join(messages)} values" if messages else None


_ROW_TESTS: dict[str, Callable[[np.ndarray], str | None]] = {
    "read": lambda row: None,  # reading each row surfaces corrupt chunks
    "depth": _depth_test,
    "labels": _label_test(),
    "binary": _label_test(0, 2),
    "index": _label_test(-1, 2**31 - 1),
}
"""The value rules of :data:`t4m.layout.schema.VALUE_RULES` tested row by row."""


def _open(checker: _Checker, path: Path) -> h5py.File | None:
    try:
        return h5py.File(path, "r")
    except Exception as err:  # h5py raises OSError for most corruptions, but not only
        checker.add(path, f"unreadable HDF5 file: {err}")
        return None


def _check_values(checker: _Checker, path: Path, ds: h5py.Dataset, field: Field) -> None:
    """``field.values``'s test of a dataset whose shape and dtype fit ``field``."""
    rule = field.values
    what = "frames" if field.shape[:1] == ("T",) else "rows"
    if rule == "binary" and ds.dtype.kind == "b":
        return  # bools are 0 or 1
    if rule in _ROW_TESTS:
        checker.report_scan(path, field.key, checker.scan(path, ds, _ROW_TESTS[rule], what), what)
    elif rule in ("finite", "rotation"):
        try:
            values = np.asarray(ds[()], dtype=np.float64)
        except (OSError, ValueError, RuntimeError) as err:
            checker.add(path, f"'{field.key}' is unreadable: {err}")
            return
        if not isinstance(field.shape[0], str):  # one fixed-size array
            if not np.isfinite(values).all():
                checker.add(path, f"'{field.key}' holds non-finite values")
            return
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1)).tolist()
        if bad:
            checker.add(path, f"'{field.key}' holds non-finite values in {_listing(bad)}")
        if rule == "rotation":
            norms = np.linalg.norm(values, axis=1)
            off = np.flatnonzero(np.isfinite(norms) & (np.abs(norms - 1) > QUATERNION_TOLERANCE))
            if off.size:
                worst = float(norms[off[np.argmax(np.abs(norms[off] - 1))]])
                checker.add(
                    path,
                    f"'{field.key}' are not unit quaternions (the pose is not rigid) in "
                    f"{_listing(off.tolist())}: norm {worst:.4g}",
                )


_AGREEMENT = (
    (("T",), "frame counts"),
    (("N",), "row counts"),
    (("H", "W"), "sizes"),
    (("Hm", "Wm"), "map sizes"),
)
"""Shape symbols (:mod:`t4m.layout.schema`) that must agree within a file, and what messages call them."""


def _check_agreement(checker: _Checker, path: Path, record: Record, found: dict[str, h5py.Dataset]) -> None:
    """Sizes a record's fields share by symbol (frames, image or map sizes) agree within the file."""
    sizes = {
        key: record[key].sizes(ds.shape) for key, ds in found.items() if record[key].fits_shape(ds.shape)
    }
    for symbols, what in _AGREEMENT:
        values = {
            key: tuple(s[d] for d in symbols) for key, s in sizes.items() if all(d in s for d in symbols)
        }
        if len(set(values.values())) > 1:
            if what == "sizes":  # images in per-frame files, floor cells in floor files
                what = "image sizes" if any("T" in s for s in sizes.values()) else "map sizes"
            listed = ", ".join(f"{key} {'x'.join(map(str, v))}" for key, v in values.items())
            checker.add(path, f"{what} disagree: {listed}")


def _check_record(checker: _Checker, path: Path, f: h5py.File, record: Record) -> dict[str, h5py.Dataset]:
    """Every field of ``record`` in the open file: present if required, shape, dtype, values, agreement.

    Returns:
        ``{key: dataset}`` of the fields present (whatever their shape or dtype).
    """
    found = {}
    for field in record:
        ds = checker.dataset(f, path, field.key, required=field.required)
        if ds is None:
            continue
        found[field.key] = ds
        shape_ok = checker.shape(path, ds, field.shape_text, field.fits_shape(ds.shape))
        dtype_ok = field.fits_dtype(ds.dtype)
        if not dtype_ok:
            checker.add(path, f"'{field.key}' has dtype {ds.dtype}, expected {field.dtype_text}")
        if shape_ok and dtype_ok:
            _check_values(checker, path, ds, field)
    _check_agreement(checker, path, record, found)
    return found


def _check_index(checker: _Checker) -> list[str] | None:
    path = checker.root / SEMMAP_INDEX_FILE
    names = checker.read_json(path, required=True)
    if names is None:
        return None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        checker.add(path, "must be a JSON list of crop file names")
        return None
    counts: dict[str, int] = {}
    for n in names:
        counts[n] = counts.get(n, 0) + 1
    duplicates = sorted(n for n, k in counts.items() if k > 1)
    if duplicates:
        checker.add(path, f"lists {len(duplicates)} names more than once, e.g. {duplicates[:MAX_LISTED]}")
    return names


def _check_semmap(checker: _Checker, names: list[str] | None) -> tuple[int, int] | None:
    """Check the ground-truth crops; return their (Hm, Wm) when readable."""
    path = checker.root / SEMMAP_FILE
    if not path.exists():
        checker.add(path, "missing")
        return None
    f = _open(checker, path)
    if f is None:
        return None
    with f:
        maps = _check_record(checker, path, f, CROP_MAPS).get(SEMANTIC_MAPS.key)
        if maps is None or not SEMANTIC_MAPS.fits_shape(maps.shape):
            return None
        if names is not None and maps.shape[0] != len(names):
            checker.add(path, f"holds {maps.shape[0]} maps but {SEMMAP_INDEX_FILE} names {len(names)}")
        return tuple(maps.shape[1:])  # type: ignore[return-value]


def _check_splits(checker: _Checker, index: set[str] | None) -> dict[str, list[str]]:
    """Check ``splits.json`` (t4m's split lists, optional); return {crop name: [splits]}."""
    path = checker.root / CROP_SPLITS_FILE
    splits = checker.read_json(path, required=False)
    listed: dict[str, list[str]] = {}
    if splits is None:
        return listed
    if not isinstance(splits, dict) or not all(
        isinstance(v, list) and all(isinstance(n, str) for n in v) for v in splits.values()
    ):
        checker.add(path, "must map split names to lists of crop names")
        return listed
    for split, names in splits.items():
        for name in names:
            listed.setdefault(name, []).append(split)
        if index is not None:
            orphans = [n for n in names if n not in index]
            if orphans:
                checker.add(
                    path,
                    f"split '{split}' lists {len(orphans)} crops with no row in {SEMMAP_INDEX_FILE}, "
                    f"e.g. {orphans[:MAX_LISTED]}",
                )
    return listed


def _check_frames(checker: _Checker, path: Path, record: Record, map_shape: tuple[int, int] | None) -> None:
    """A crop or tour file (``record``: :data:`CROP` or :data:`TOUR`); a crop's ``map_size`` attribute
    against the ground truth's (Hm, Wm)."""
    f = _open(checker, path)
    if f is None:
        return
    with f:
        _check_record(checker, path, f, record)
        size = f.attrs.get("map_size")
        if size is not None and map_shape is not None and tuple(int(s) for s in np.ravel(size)) != map_shape:
            checker.add(
                path, f"attribute map_size {tuple(np.ravel(size))} differs from the maps' {map_shape}"
            )


def _check_maxh(checker: _Checker, path: Path, map_shape: tuple[int, int] | None) -> None:
    f = _open(checker, path)
    if f is None:
        return
    with f:
        indices = _check_record(checker, path, f, MAXH).get(MAXH_INDICES.key)
        if indices is None or not MAXH_INDICES.fits_shape(indices.shape) or map_shape is None:
            return
        if indices.shape[1] != map_shape[0] * map_shape[1]:
            checker.add(path, f"'indices' has {indices.shape[1]} cells per frame, the maps {map_shape}")


def _check_floor(checker: _Checker, path: Path, record: Record, expected: tuple[int, int] | None) -> None:
    """A whole-floor file (``record``: :data:`FLOOR` or :data:`FLOOR_OBSERVED`); each map's (H, W) against
    the floor map ``expected`` of ``semmap_GT_info.json``."""
    f = _open(checker, path)
    if f is None:
        return
    with f:
        found = _check_record(checker, path, f, record)
        for key, ds in found.items():
            if expected is not None and record[key].fits_shape(ds.shape) and tuple(ds.shape) != expected:
                checker.add(
                    path,
                    f"'{key}' has shape {tuple(ds.shape)} but {FLOOR_INFO_FILE} gives the scene a {expected} "
                    "map (dim = [W, _, H])",
                )


def _check_floor_info(checker: _Checker) -> dict[str, tuple[int, int]]:
    """Check the root's ``semmap_GT_info.json`` (optional); return ``{env: (H, W)}``."""
    path = checker.root / FLOOR_INFO_FILE
    raw = checker.read_json(path, required=False)
    if raw is None:
        return {}
    try:
        floors = parse_floor_maps(raw, source=FLOOR_INFO_FILE)
    except ValueError as err:
        checker.add(path, str(err).removeprefix(f"{FLOOR_INFO_FILE} "))
        return {}
    bad = sorted(env for env, floor in floors.items() if floor.width < 1 or floor.height < 1)
    if bad:
        checker.add(path, f"gives {len(bad)} scenes an empty map (dim W or H < 1), e.g. {bad[:MAX_LISTED]}")
    return {env: (floor.height, floor.width) for env, floor in floors.items()}


def _check_scene_splits(checker: _Checker) -> None:
    path = checker.root / SPLITS_INFO_FILE
    raw = checker.read_json(path, required=False)
    if raw is None:
        return
    try:
        parse_scene_splits(raw, source=SPLITS_INFO_FILE)
    except ValueError as err:
        checker.add(path, str(err).removeprefix(f"{SPLITS_INFO_FILE} "))


def _check_crop_info(
    checker: _Checker, map_shape: tuple[int, int] | None, floors: dict[str, tuple[int, int]]
) -> dict[str, tuple[int, ...]] | None:
    """Check ``info_training_data_crops.json`` (optional); return ``{crop name: dim}`` of its good entries."""
    path = checker.root / CROP_INFO_FILE
    raw = checker.read_json(path, required=False)
    if raw is None:
        return None
    if not isinstance(raw, dict):
        checker.add(path, 'must map crop file names to {"dim": [min_y, max_y, min_x, max_x]}')
        return None
    dims: dict[str, tuple[int, ...]] = {}
    malformed, wrong_size, outside = [], [], []
    for file, entry in raw.items():
        dim = entry.get("dim") if isinstance(entry, dict) else None
        if not (isinstance(dim, list) and len(dim) == 4 and all(isinstance(v, int) for v in dim)):
            malformed.append(file)
            continue
        name = Path(file).stem
        dims[name] = tuple(dim)
        min_y, max_y, min_x, max_x = dim
        if map_shape is not None and (max_y - min_y + 1, max_x - min_x + 1) != map_shape:
            wrong_size.append(file)
        floor = floors.get("_".join(name.split("_")[:2]))
        if floor is not None and not (0 <= min_y <= max_y < floor[0] and 0 <= min_x <= max_x < floor[1]):
            outside.append(file)
    if malformed:
        checker.add(
            path,
            f'{len(malformed)} entries are not {{"dim": [min_y, max_y, min_x, max_x]}} (four ints), '
            f"e.g. {malformed[:MAX_LISTED]}",
        )
    if wrong_size:
        checker.add(
            path,
            f"{len(wrong_size)} crops span other than the maps' {map_shape} cells (max inclusive), "
            f"e.g. {wrong_size[:MAX_LISTED]}",
        )
    if outside:
        checker.add(
            path,
            f"{len(outside)} crops reach outside their floor map ({FLOOR_INFO_FILE} dim), "
            f"e.g. {outside[:MAX_LISTED]}",
        )
    return dims


def _has_world_shift(path: Path) -> bool:
    try:
        with h5py.File(path, "r") as f:
            return MAP_WORLD_SHIFT.key in f
    except Exception:  # an unreadable file is reported by its own check
        return True


def _h5_files(folder: Path) -> Iterable[Path]:
    return sorted(folder.glob("*.h5")) if folder.is_dir() else []


def _guarded(checker: _Checker, path: Path, check: Callable[..., None], *args: object) -> None:
    """Run one file's check; an unexpected failure becomes a problem of that file, not a crash."""
    try:
        check(checker, path, *args)
    except Exception as err:
        checker.add(path, f"unreadable: {type(err).__name__}: {err}")


def check_dataset(root: str | Path) -> list[Problem]:
    """Every problem of the dataset folder ``root`` (SMNet layout), in a stable order; [] when clean."""
    root = Path(root)
    checker = _Checker(root)
    if not root.is_dir():
        return [Problem(str(root), "dataset folder not found")]

    names = _check_index(checker)
    map_shape = _check_semmap(checker, names)
    floors = _check_floor_info(checker)
    _check_scene_splits(checker)
    placed = _check_crop_info(checker, map_shape, floors)
    index = {Path(n).stem: row for row, n in enumerate(names)} if names is not None else None
    listed = _check_splits(checker, set(index) if index is not None else None)

    crops_dir = root / CROPS_DIR
    if not crops_dir.is_dir():
        checker.add(crops_dir, "missing folder")
    present = {p.stem: p for p in _h5_files(crops_dir)}
    wanted = set(listed) | set(index or {})
    for name in sorted(wanted - set(present)):
        sources = []
        if index is not None and name in index:
            sources.append(f"{SEMMAP_INDEX_FILE} (row {index[name]})")
        if name in listed:
            sources.append(f"{CROP_SPLITS_FILE} ({', '.join(listed[name])})")
        checker.add(crops_dir / f"{name}.h5", f"missing: listed in {' and '.join(sources)}")
    for name, path in sorted(present.items()):
        if index is not None and name not in index:
            checker.add(path, f"has no ground-truth row in {SEMMAP_INDEX_FILE}")
        _guarded(checker, path, _check_frames, CROP, map_shape)
        if (placed is None or name not in placed) and not _has_world_shift(path):
            checker.add(
                path,
                f"has no map_world_shift and no entry in {CROP_INFO_FILE}: its map cannot be placed in the "
                f"world (add its 'dim' to {CROP_INFO_FILE}, with its floor in {FLOOR_INFO_FILE})",
            )

    for folder in sorted(root.glob(f"{MAXH_PREFIX}*")):
        for path in _h5_files(folder):
            _guarded(checker, path, _check_maxh, map_shape)
    for path in _h5_files(root / TOURS_DIR):
        _guarded(checker, path, _check_frames, TOUR, None)
    for folder, record in ((FLOOR_SEMMAP_DIR, FLOOR), (OBSERVED_DIR, FLOOR_OBSERVED)):
        for path in _h5_files(root / folder):
            _guarded(checker, path, _check_floor, record, floors.get(path.stem))
    for name in ("envs_splits.json", "semmap_GT_info.json"):
        checker.read_json(root / "reference-data" / name, required=False)
    return checker.problems


def summarise(root: str | Path) -> str:
    """One line describing what :func:`check_dataset` looked at (for a clean report)."""
    root = Path(root)
    crops = len(list(_h5_files(root / CROPS_DIR)))
    try:
        with h5py.File(root / SEMMAP_FILE, "r") as f:
            maps = str(f[SEMANTIC_MAPS.key].shape[0])
    except (OSError, KeyError):
        maps = "?"
    tours = len(list(_h5_files(root / TOURS_DIR)))
    floors = f", {tours} whole-floor tours" if tours else ""
    return f"{root}: OK, {crops} crop files{floors} and {maps} ground-truth maps checked, no problems found"
