"""Validation of a dataset folder in the SMNet / Trans4Map layout (docs/data.md), behind ``t4m-data check``.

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
    CROP_INFO_FILE,
    CROPS_DIR,
    FLOOR_INFO_FILE,
    MAXH_PREFIX,
    QUATERNION_TOLERANCE,
    SEMMAP_FILE,
    SEMMAP_INDEX_FILE,
    SPLITS_INFO_FILE,
    TOURS_DIR,
)

__all__ = [
    "CROPS_DIR",
    "MAXH_PREFIX",
    "SEMMAP_FILE",
    "SEMMAP_INDEX_FILE",
    "TOURS_DIR",
    "Problem",
    "check_dataset",
]

SPLITS_FILE = "splits.json"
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


def _open(checker: _Checker, path: Path) -> h5py.File | None:
    try:
        return h5py.File(path, "r")
    except Exception as err:  # h5py raises OSError for most corruptions, but not only
        checker.add(path, f"unreadable HDF5 file: {err}")
        return None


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
    map_shape = None
    with f:
        maps = checker.dataset(f, path, "semantic_maps")
        masks = checker.dataset(f, path, "observed_masks")
        if maps is not None and checker.shape(path, maps, "(N, Hm, Wm)", maps.ndim == 3):
            map_shape = tuple(maps.shape[1:])
            if names is not None and maps.shape[0] != len(names):
                checker.add(path, f"holds {maps.shape[0]} maps but {SEMMAP_INDEX_FILE} names {len(names)}")
            if checker.dtype(path, maps, "iu", "an integer type"):
                checker.report_scan(
                    path, "semantic_maps", checker.scan(path, maps, _label_test(), "rows"), "rows"
                )
        if masks is not None:
            if maps is not None and masks.shape != maps.shape:
                checker.add(path, f"'observed_masks' has shape {masks.shape}, 'semantic_maps' {maps.shape}")
            if masks.dtype.kind in "iu":
                found = checker.scan(path, masks, _label_test(0, 2), "rows")
                checker.report_scan(path, "observed_masks", found, "rows")
            else:
                checker.dtype(path, masks, "b", "bool")
    return map_shape  # type: ignore[return-value]


def _check_splits(checker: _Checker, index: set[str] | None) -> dict[str, list[str]]:
    """Check ``splits.json`` (t4m's split lists, optional); return {crop name: [splits]}."""
    path = checker.root / SPLITS_FILE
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


def _frames(ds: h5py.Dataset | None) -> int | None:
    return ds.shape[0] if ds is not None and ds.ndim >= 1 else None


def _check_crop(checker: _Checker, path: Path, map_shape: tuple[int, int] | None) -> None:
    f = _open(checker, path)
    if f is None:
        return
    with f:
        rgb = checker.dataset(f, path, "rgb")
        depth = checker.dataset(f, path, "depth")
        positions = checker.dataset(f, path, "sensor_positions")
        rotations = checker.dataset(f, path, "sensor_rotations")
        semantic = checker.dataset(f, path, "semantic", required=False)
        points = checker.dataset(f, path, "projection_indices", required=False)
        outliers = checker.dataset(f, path, "masks_outliers", required=False)

        if rgb is not None:
            ok = checker.shape(path, rgb, "(T, H, W, 3)", rgb.ndim == 4 and rgb.shape[3] == 3)
            if rgb.dtype != np.uint8:
                checker.add(path, f"'rgb' has dtype {rgb.dtype}, expected uint8")
            elif ok:
                checker.scan(path, rgb, lambda row: None)  # reads each frame: surfaces corrupt chunks
        if depth is not None:
            ok = checker.shape(path, depth, "(T, H, W)", depth.ndim == 3)
            if checker.dtype(path, depth, "f", "a float type") and ok:
                checker.report_scan(path, "depth", checker.scan(path, depth, _depth_test))
        for ds, width in ((positions, 3), (rotations, 4)):
            if ds is None:
                continue
            ok = checker.shape(path, ds, f"(T, {width})", ds.ndim == 2 and ds.shape[1] == width)
            ok = checker.dtype(path, ds, "f", "a float type") and ok
            if not ok:
                continue
            try:
                values = np.asarray(ds[()], dtype=np.float64)
            except (OSError, ValueError, RuntimeError) as err:
                checker.add(path, f"'{ds.name.lstrip('/')}' is unreadable: {err}")
                continue
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1)).tolist()
            if bad:
                checker.add(path, f"'{ds.name.lstrip('/')}' holds non-finite values in {_listing(bad)}")
            if ds is rotations:
                norms = np.linalg.norm(values, axis=1)
                off = np.flatnonzero(np.isfinite(norms) & (np.abs(norms - 1) > QUATERNION_TOLERANCE))
                if off.size:
                    worst = float(norms[off[np.argmax(np.abs(norms[off] - 1))]])
                    checker.add(
                        path,
                        f"'sensor_rotations' are not unit quaternions (the pose is not rigid) in "
                        f"{_listing(off.tolist())}: norm {worst:.4g}",
                    )
        if semantic is not None:
            ok = checker.shape(path, semantic, "(T, H, W)", semantic.ndim == 3)
            if checker.dtype(path, semantic, "iu", "an integer type") and ok:
                checker.report_scan(path, "semantic", checker.scan(path, semantic, _label_test()))
        if points is not None:
            checker.shape(path, points, "(T, H, W, 3)", points.ndim == 4 and points.shape[3] == 3)
        if outliers is not None:
            checker.shape(path, outliers, "(T, H, W)", outliers.ndim == 3)

        _check_agreement(
            checker,
            path,
            {
                "rgb": rgb,
                "depth": depth,
                "sensor_positions": positions,
                "sensor_rotations": rotations,
                "semantic": semantic,
                "projection_indices": points,
                "masks_outliers": outliers,
            },
        )
        for key, shape in (("intrinsics", (3, 3)), ("map_world_shift", (3,))):
            ds = checker.dataset(f, path, key, required=False)
            if ds is None:
                continue
            if checker.shape(path, ds, str(shape), ds.shape == shape) and checker.dtype(
                path, ds, "fiu", "a number type"
            ):
                try:
                    if not np.isfinite(np.asarray(ds[()], dtype=np.float64)).all():
                        checker.add(path, f"'{key}' holds non-finite values")
                except (OSError, ValueError, RuntimeError) as err:
                    checker.add(path, f"'{key}' is unreadable: {err}")
        size = f.attrs.get("map_size")
        if size is not None and map_shape is not None and tuple(int(s) for s in np.ravel(size)) != map_shape:
            checker.add(
                path, f"attribute map_size {tuple(np.ravel(size))} differs from the maps' {map_shape}"
            )


def _check_agreement(checker: _Checker, path: Path, arrays: dict[str, h5py.Dataset | None]) -> None:
    frames = {key: _frames(ds) for key, ds in arrays.items() if _frames(ds) is not None}
    if len(set(frames.values())) > 1:
        counts = ", ".join(f"{key} {n}" for key, n in frames.items())
        checker.add(path, f"frame counts disagree: {counts}")
    sizes = {
        key: tuple(ds.shape[1:3])
        for key, ds in arrays.items()
        if ds is not None
        and key in ("rgb", "depth", "semantic", "projection_indices", "masks_outliers")
        and ds.ndim >= 3
    }
    if len(set(sizes.values())) > 1:
        checker.add(
            path, "image sizes disagree: " + ", ".join(f"{key} {h}x{w}" for key, (h, w) in sizes.items())
        )


def _check_maxh(checker: _Checker, path: Path, map_shape: tuple[int, int] | None) -> None:
    f = _open(checker, path)
    if f is None:
        return
    with f:
        indices = checker.dataset(f, path, "indices")
        outliers = checker.dataset(f, path, "masks_outliers", required=False)
        if indices is None:
            return
        ok = checker.shape(path, indices, "(T, Hm * Wm)", indices.ndim == 2)
        ok = checker.dtype(path, indices, "iu", "an integer type") and ok
        if ok and map_shape is not None and indices.shape[1] != map_shape[0] * map_shape[1]:
            checker.add(path, f"'indices' has {indices.shape[1]} cells per frame, the maps {map_shape}")
        if ok:
            checker.report_scan(path, "indices", checker.scan(path, indices, _label_test(-1, 2**31 - 1)))
        if outliers is not None:
            checker.shape(path, outliers, "(T, H, W)", outliers.ndim == 3)
            if outliers.ndim >= 1 and indices.ndim >= 1 and outliers.shape[0] != indices.shape[0]:
                checker.add(
                    path,
                    f"frame counts disagree: indices {indices.shape[0]}, masks_outliers {outliers.shape[0]}",
                )


def _check_floor(checker: _Checker, path: Path, key: str, expected: tuple[int, int] | None) -> None:
    f = _open(checker, path)
    if f is None:
        return
    with f:
        ds = checker.dataset(f, path, key)
        if ds is None or not checker.shape(path, ds, "(H, W)", ds.ndim == 2):
            return
        if expected is not None and tuple(ds.shape) != expected:
            checker.add(
                path,
                f"'{key}' has shape {tuple(ds.shape)} but {FLOOR_INFO_FILE} gives the scene a {expected} map "
                "(dim = [W, _, H])",
            )
        if key == "map_semantic" and checker.dtype(path, ds, "iu", "an integer type"):
            checker.report_scan(path, key, checker.scan(path, ds, _label_test(), "rows"), "rows")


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
            return "map_world_shift" in f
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
            sources.append(f"{SPLITS_FILE} ({', '.join(listed[name])})")
        checker.add(crops_dir / f"{name}.h5", f"missing: listed in {' and '.join(sources)}")
    for name, path in sorted(present.items()):
        if index is not None and name not in index:
            checker.add(path, f"has no ground-truth row in {SEMMAP_INDEX_FILE}")
        _guarded(checker, path, _check_crop, map_shape)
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
        _guarded(checker, path, _check_crop, None)
    for folder, key in (("semmap", "map_semantic"), ("observed_masks", "observed_map")):
        for path in _h5_files(root / folder):
            _guarded(checker, path, _check_floor, key, floors.get(path.stem))
    for name in ("envs_splits.json", "semmap_GT_info.json"):
        checker.read_json(root / "reference-data" / name, required=False)
    return checker.problems


def summarise(root: str | Path) -> str:
    """One line describing what :func:`check_dataset` looked at (for a clean report)."""
    root = Path(root)
    crops = len(list(_h5_files(root / CROPS_DIR)))
    try:
        with h5py.File(root / SEMMAP_FILE, "r") as f:
            maps = str(f["semantic_maps"].shape[0])
    except (OSError, KeyError):
        maps = "?"
    tours = len(list(_h5_files(root / TOURS_DIR)))
    floors = f", {tours} whole-floor tours" if tours else ""
    return f"{root}: OK, {crops} crop files{floors} and {maps} ground-truth maps checked, no problems found"
