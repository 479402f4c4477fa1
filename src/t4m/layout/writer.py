"""Atomic writers of the layout's HDF5 and JSON files.

Every file is written under a temporary name beside its final path (``.{name}.{pid}.tmp``, which no reader
globs for) and renamed into place once complete, so an interrupted writer never leaves a half file that a
later check or resume takes for a finished one.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import h5py
import numpy as np
import torch

from t4m.files import atomic_path
from t4m.layout.batch import Frames
from t4m.layout.frames import decode_frames, encode_frames
from t4m.layout.schema import (
    DEPTH,
    INTRINSICS,
    OBSERVED_MASKS,
    RGB,
    SEMANTIC,
    SEMANTIC_MAPS,
    SENSOR_POSITIONS,
    SENSOR_ROTATIONS,
)

__all__ = [
    "FramesWriter",
    "read_semmaps",
    "write_frames",
    "write_h5",
    "write_json",
    "write_semmaps",
]

_GZIP = {"compression": "gzip", "compression_opts": 1}


def write_json(path: str | Path, value: object) -> None:
    """Write JSON atomically (indented, one trailing newline)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(value, indent=1) + "\n")


def _storage(array: np.ndarray, compression: str | None) -> dict:
    """Per-frame chunks and gzip for image-like arrays (ndim >= 3), gzip for large 2-D ones."""
    if compression is None or 0 in array.shape:
        return {}
    if array.ndim >= 3:
        return {"chunks": (1, *array.shape[1:]), **_GZIP}
    return dict(_GZIP) if array.ndim == 2 and array.size > 1024 else {}


def write_h5(
    path: str | Path,
    datasets: Mapping[str, np.ndarray],
    attrs: Mapping[str, object] | None = None,
    compression: str | None = "gzip",
) -> None:
    """Write ``datasets`` (name -> array, in order) and file attributes into ``path``, atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for key, value in datasets.items():
            array = np.asarray(value)
            f.create_dataset(key, data=array, **_storage(array, compression))
        for key, value in (attrs or {}).items():
            f.attrs[key] = value


class FramesWriter:
    """Write a crop or tour file frame chunk by frame chunk; it appears at its path only once closed.

    Use as a context manager: the per-frame datasets (:data:`t4m.layout.schema.FRAME_FIELDS`) grow with each
    :meth:`append`; on a
    clean exit the file is renamed into place, on an exception it is removed.

    Args:
        path: the ``.h5`` file.
        intrinsics: ``(3, 3)`` pixels to store (None: store none, readers assume SMNet's preset).
        attrs: file attributes.
        compression: ``"gzip"`` (level 1, per-frame chunks) or None.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        intrinsics: torch.Tensor | None = None,
        attrs: Mapping[str, object] | None = None,
        compression: str | None = "gzip",
    ) -> None:
        self.path = Path(path)
        self.intrinsics = intrinsics
        self.attrs = dict(attrs or {})
        self.compression = compression
        self.frames = 0

    def __enter__(self) -> FramesWriter:
        self._atomic = atomic_path(self.path)
        self._file = h5py.File(self._atomic.__enter__(), "w")
        if self.intrinsics is not None:
            self._file.create_dataset(INTRINSICS.key, data=INTRINSICS.stored(self.intrinsics.detach().cpu()))
        for key, value in self.attrs.items():
            self._file.attrs[key] = value
        return self

    def __exit__(self, kind, error, trace) -> bool:
        self._file.close()
        return bool(self._atomic.__exit__(kind, error, trace))

    def _grow(self, key: str, array: np.ndarray) -> None:
        f = self._file
        if key not in f:
            storage = _storage(array, self.compression) if array.ndim >= 3 else {}
            if "chunks" not in storage:
                storage["chunks"] = True
            f.create_dataset(key, data=array, maxshape=(None, *array.shape[1:]), **storage)
            return
        f[key].resize(f[key].shape[0] + array.shape[0], axis=0)
        f[key][-array.shape[0] :] = array

    def append(
        self, rgb: torch.Tensor, depth: torch.Tensor, pose: torch.Tensor, semantic: torch.Tensor | None = None
    ) -> Frames:
        """Add frames: rgb ``(t, H, W, 3)`` uint8, depth ``(t, H, W)`` metres, pose ``(t, 4, 4)`` OpenCV
        camera-to-world, semantic ``(t, H, W)`` labels (stored as ``semantic`` uint8, t4m's extension).

        Returns:
            The frames as the loaders will read them (:func:`~t4m.layout.frames.decode_frames`).
        """
        stored = {RGB.key: RGB.stored(rgb.detach().cpu().numpy()), **encode_frames(depth, pose)}
        if semantic is not None:
            stored[SEMANTIC.key] = SEMANTIC.stored(semantic.detach().cpu().numpy())
        for key, array in stored.items():
            self._grow(key, array)
        self.frames += int(stored[RGB.key].shape[0])
        return decode_frames(
            stored[RGB.key], stored[DEPTH.key], stored[SENSOR_POSITIONS.key], stored[SENSOR_ROTATIONS.key]
        )

    def add(self, key: str, array: np.ndarray) -> None:
        """Store a further dataset as it is (e.g. ``projection_indices``, ``map_world_shift``)."""
        array = np.asarray(array)
        self._file.create_dataset(key, data=array, **_storage(array, self.compression))


def write_frames(
    path: str | Path,
    rgb: torch.Tensor,
    depth: torch.Tensor,
    pose: torch.Tensor,
    *,
    intrinsics: torch.Tensor | None = None,
    semantic: torch.Tensor | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
    attrs: Mapping[str, object] | None = None,
    compression: str | None = "gzip",
) -> Frames:
    """Write a whole crop or tour file at once (:class:`FramesWriter`), atomically.

    Args:
        path: the ``.h5`` file.
        rgb: ``(T, H, W, 3)`` uint8.
        depth: ``(T, H, W)`` z-depth in metres (0 = none).
        pose: ``(T, 4, 4)`` OpenCV camera-to-world matrices.
        intrinsics: ``(3, 3)`` pixels to store (None: store none, readers assume SMNet's preset).
        semantic: ``(T, H, W)`` per-pixel labels, stored as ``semantic`` uint8.
        extra: further datasets (e.g. ``projection_indices``, ``masks_outliers``, ``map_world_shift``).
        attrs: file attributes.
        compression: ``"gzip"`` (level 1, per-frame chunks) or None.

    Returns:
        The frames as the loaders read them back: ``rgb`` (T, 3, H, W), ``depth`` metres, ``pose``.
    """
    with FramesWriter(path, intrinsics=intrinsics, attrs=attrs, compression=compression) as writer:
        back = writer.append(rgb, depth, pose, semantic)
        for key, value in (extra or {}).items():
            writer.add(key, value)
    return back


def write_semmaps(path: str | Path, semmaps: np.ndarray, observed: np.ndarray) -> None:
    """Write ``semantic_maps`` (N, Hm, Wm) int32 and ``observed_masks`` (N, Hm, Wm) bool, atomically."""
    if semmaps.shape != observed.shape or semmaps.ndim != 3:
        raise ValueError(
            f"semmaps and observed must both be (N, Hm, Wm), got {semmaps.shape} and {observed.shape}"
        )
    write_h5(
        path,
        {
            SEMANTIC_MAPS.key: SEMANTIC_MAPS.stored(semmaps),
            OBSERVED_MASKS.key: OBSERVED_MASKS.stored(observed),
        },
    )


def read_semmaps(path: str | Path, rows: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read rows (all by default) of a semmap file: ``(n, Hm, Wm)`` int32 maps and bool observed masks."""
    with h5py.File(path, "r") as f:
        maps, masks = f[SEMANTIC_MAPS.key], f[OBSERVED_MASKS.key]
        if rows is None:
            return maps[()], masks[()]
        index = list(rows)
        if not index:
            empty = (0, *maps.shape[1:])
            return np.zeros(empty, SEMANTIC_MAPS.dtype), np.zeros(empty, OBSERVED_MASKS.dtype)
        return np.stack([maps[i] for i in index]), np.stack([masks[i] for i in index])
