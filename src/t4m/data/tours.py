"""Whole-floor test tours: every frame of a scene's tour, streamed in chunks, and its floor ground truth.

Layout under the dataset folder (docs/data.md):

- ``tours/{env}.h5``: the scene's whole test tour (:data:`t4m.layout.TOUR`) with the per-frame datasets of a
  crop file over its ``T`` frames: ``rgb`` (T, H, W, 3) uint8, ``depth`` (T, H, W) float32 in [0, 1]
  (x 10 m, 0 = none), ``sensor_positions`` (T, 3) metres, ``sensor_rotations`` (T, 4) Habitat quaternions
  x, y, z, w; optional ``intrinsics`` (3, 3) pixels (default: SMNet's preset for H x W) and ``semantic``
  (T, H, W) per-pixel labels (needed by the Seg. GT -> Proj. pipeline only). t4m's addition: the published
  pipeline renders tours live with Habitat, so they are written once to disk (``t4m-data synth-mp3d`` for
  the synthetic stand-in).
- ``semmap/{env}.h5``: ``map_semantic`` (H, W) whole-floor labels (SMNet's data release).
- ``observed_masks/{env}.h5``: ``observed_map`` (H, W) bool (SMNet's data release).
- ``semmap_GT_info.json``: floor map size ``dim`` = [W, _, H] cells and ``map_world_shift`` metres; the
  package copy (:mod:`t4m.data.reference`) when the folder has none.

Frames are read from disk only when a chunk is indexed, so a tour of thousands of frames never sits in
memory; :meth:`Trans4Map.infer_tour <t4m.models.trans4map.Trans4Map.infer_tour>` reads the chunk sequence
twice (forwards, then backwards for bidirectional memories).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import h5py
import numpy as np
import torch
from torch import Tensor

from t4m.data.reference import FLOOR_INFO_FILE, FloorMap, read_floor_maps
from t4m.data.smnet import DatasetFormatError
from t4m.layout import (
    FLOOR_SEMMAP_DIR,
    OBSERVED_DIR,
    TOUR,
    TOURS_DIR,
    Frames,
    file_intrinsics,
    read_frames,
    scene_file,
)
from t4m.layout.schema import MAP_SEMANTIC, OBSERVED_MAP, RGB

__all__ = ["FloorTour", "TourChunks", "WholeFloorTours", "tour_files"]

DEFAULT_CHUNK_FRAMES = 20
"""Frames per chunk unless told otherwise (one crop's worth in the published data)."""

_PRODUCERS = {
    "tour": "the scene's whole test tour (per-frame datasets as in smnet_training_data/ crops); t4m cannot "
    "render tours, write them from your Habitat renders, or run `t4m-data synth-mp3d ROOT` for the "
    "synthetic stand-in",
    "semmap": "whole-floor ground truth with `map_semantic` (H, W), from SMNet's data release (semmap/)",
    "observed": "whole-floor observed mask with `observed_map` (H, W) bool, from SMNet's data release "
    "(observed_masks/)",
}


def tour_files(root: str | Path, env: str) -> dict[str, Path]:
    """Paths of scene ``env``'s files under ``root``: keys ``tour``, ``semmap`` and ``observed``."""
    return {
        "tour": scene_file(root, TOURS_DIR, env),
        "semmap": scene_file(root, FLOOR_SEMMAP_DIR, env),
        "observed": scene_file(root, OBSERVED_DIR, env),
    }


def _dataset_shape(path: Path, key: str, what: str) -> tuple[int, ...]:
    """Shape of dataset ``key`` of ``path`` without reading it."""
    try:
        with h5py.File(path, "r") as f:
            if key not in f:
                raise DatasetFormatError(f"{path} has no dataset '{key}' ({what}); it holds {sorted(f)}.")
            return tuple(f[key].shape)
    except OSError as err:
        raise DatasetFormatError(f"Cannot read {path}: {err}") from err


def _read_map(path: Path, key: str, dtype: type) -> np.ndarray:
    try:
        with h5py.File(path, "r") as f:
            return np.asarray(f[key], dtype=dtype)
    except (OSError, KeyError) as err:
        raise DatasetFormatError(f"Cannot read '{key}' of {path}: {err}") from err


class TourChunks(Sequence[Frames]):
    """Lazy chunks of a tour file: ``[k]`` reads frames ``k * size .. (k + 1) * size - 1`` from disk.

    Each chunk is a :class:`t4m.layout.Frames` with a batch dimension of 1: ``rgb`` (1, t, 3, H, W) uint8,
    ``depth`` (1, t, H, W) float32 metres (0 = no depth), ``pose`` (1, t, 4, 4) float32 OpenCV
    camera-to-world, and ``semantic`` (1, t, H, W) per-pixel labels as stored where the tour file has them;
    t = ``size`` except for a shorter last chunk. The file is opened per read and closed again.
    """

    def __init__(self, path: str | Path, num_frames: int, size: int) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"chunk size must be a positive number of frames, got {size!r}.")
        self.path = Path(path)
        self.num_frames = int(num_frames)
        self.size = size

    def __len__(self) -> int:
        return math.ceil(self.num_frames / self.size)

    def __getitem__(self, k: int) -> Frames:  # type: ignore[override]
        if isinstance(k, slice):
            raise TypeError("TourChunks takes one chunk index at a time, not a slice.")
        count = len(self)
        if not -count <= k < count:
            raise IndexError(f"chunk {k} out of range: {self.path} has {count} chunks of {self.size} frames.")
        k %= count
        frames = slice(k * self.size, min((k + 1) * self.size, self.num_frames))
        try:
            with h5py.File(self.path, "r") as f:
                chunk = read_frames(f, frames)
        except (OSError, KeyError, ValueError) as err:
            raise DatasetFormatError(
                f"Cannot read frames {frames.start}..{frames.stop - 1} of {self.path}: {err}"
            ) from err
        return Frames(**{key: value[None] for key, value in chunk.items()})


class FloorTour:
    """One scene's whole test tour and its floor ground truth (see the module docstring for the files).

    Attributes:
        env: scene name, e.g. ``"2azQ1b91cZZ_0"``.
        map_size: (H, W) cells of the floor map.
        world_shift: (3,) float32 metres, world [x, y, z] of floor cell (0, 0) (y unused).
        intrinsics: (3, 3) float32 pixels: the tour file's ``intrinsics`` or SMNet's preset.
        num_frames: frames in the tour.
        image_size: (H, W) pixels of the frames.
        files: paths ``tour``, ``semmap`` and ``observed`` (:func:`tour_files`).
        chunk_frames: default chunk size of :meth:`chunks`.

    ``semmap`` (H, W) int64 and ``observed`` (H, W) bool are read on first access.
    """

    def __init__(self, env: str, files: dict[str, Path], floor: FloorMap, chunk_frames: int) -> None:
        self.env = env
        self.files = files
        self.map_size = (floor.height, floor.width)
        self.world_shift = torch.tensor(floor.world_shift, dtype=torch.float32)
        self.chunk_frames = chunk_frames
        tour = files["tour"]
        try:
            with h5py.File(tour, "r") as f:
                missing = [k for k in TOUR.required if k not in f]
                if missing:
                    raise DatasetFormatError(
                        f"{tour} lacks the per-frame datasets {missing} of a tour file; it holds {sorted(f)}."
                    )
                shapes = {k: tuple(f[k].shape) for k in TOUR.required}
                self._check_frames(shapes)
                self.num_frames = shapes[RGB.key][0]
                self.image_size = shapes[RGB.key][1:3]
                self.intrinsics = file_intrinsics(f, *self.image_size)
        except OSError as err:
            raise DatasetFormatError(f"Cannot read {tour}: {err}") from err
        if tuple(self.intrinsics.shape) != (3, 3):
            raise DatasetFormatError(
                f"{tour}: 'intrinsics' must be (3, 3), got {tuple(self.intrinsics.shape)}."
            )
        for name, key in (("semmap", MAP_SEMANTIC.key), ("observed", OBSERVED_MAP.key)):
            shape = _dataset_shape(files[name], key, _PRODUCERS[name])
            if shape != self.map_size:
                raise DatasetFormatError(
                    f"{files[name]}: '{key}' is {shape} but {FLOOR_INFO_FILE} gives scene {env} a floor "
                    f"map of (H, W) = {self.map_size} (dim = [W, _, H]); the ground truth and the floor "
                    "geometry must come from the same release."
                )

    def _check_frames(self, shapes: dict[str, tuple[int, ...]]) -> None:
        """The required datasets' shapes fit the declared :data:`~t4m.layout.TOUR` record and share the
        frame count ``T`` and image size ``H x W`` of ``rgb``."""
        tour = self.files["tour"]
        first = TOUR[RGB.key]
        if not first.fits_shape(shapes[RGB.key]):
            raise DatasetFormatError(
                f"{tour}: 'rgb' must be {first.shape_text} uint8, got {shapes[RGB.key]}."
            )
        sizes = first.sizes(shapes[RGB.key])
        if sizes["T"] == 0:
            raise DatasetFormatError(f"{tour} holds no frames.")
        for key in TOUR.required:
            field = TOUR[key]
            expected = tuple(sizes.get(d, d) if isinstance(d, str) else d for d in field.shape)
            if shapes[key] != expected:
                raise DatasetFormatError(
                    f"{tour}: '{key}' is {shapes[key]}, expected {field.shape_text} = {expected} with 'rgb' "
                    f"{shapes[RGB.key]}."
                )

    def chunks(self, size: int | None = None) -> TourChunks:
        """The tour as a lazy sequence of chunks of ``size`` frames (default ``chunk_frames``)."""
        return TourChunks(self.files["tour"], self.num_frames, size or self.chunk_frames)

    @cached_property
    def semmap(self) -> Tensor:
        """(H, W) int64 whole-floor ground-truth labels."""
        return torch.from_numpy(_read_map(self.files["semmap"], MAP_SEMANTIC.key, np.int64))

    @cached_property
    def observed(self) -> Tensor:
        """(H, W) bool, the floor cells the ground truth counts as observed."""
        return torch.from_numpy(_read_map(self.files["observed"], OBSERVED_MAP.key, bool))

    def __repr__(self) -> str:
        return (
            f"FloorTour(env={self.env!r}, num_frames={self.num_frames}, image_size={self.image_size}, "
            f"map_size={self.map_size})"
        )


class WholeFloorTours(Sequence[FloorTour]):
    """The whole-floor test tours of some scenes of a dataset folder: ``[i]`` opens scene ``envs[i]``.

    Args:
        root: dataset folder holding ``tours/``, ``semmap/``, ``observed_masks/`` and optionally
            ``semmap_GT_info.json``.
        envs: scene names, in order.
        resolution: metres per floor-map cell (``data.resolution``; 0.02 for Matterport3D). The model that
            maps the tours must use the same.
        frames_per_chunk: default chunk size of each tour's :meth:`FloorTour.chunks`.

    Raises:
        ValueError: no scenes, a bad resolution or chunk size, or a scene without floor geometry.
        FileNotFoundError: a scene's file is missing (all missing files are listed, with what writes them).
    """

    def __init__(
        self,
        root: str | Path,
        envs: Sequence[str],
        resolution: float,
        frames_per_chunk: int = DEFAULT_CHUNK_FRAMES,
    ) -> None:
        self.root = Path(root)
        self.envs = [str(env) for env in envs]
        if not self.envs:
            raise ValueError(f"No scenes to evaluate under {self.root}: the scene list is empty.")
        if not (isinstance(resolution, int | float) and resolution > 0):
            raise ValueError(f"resolution must be a positive number of metres per cell, got {resolution!r}.")
        if (
            isinstance(frames_per_chunk, bool)
            or not isinstance(frames_per_chunk, int)
            or frames_per_chunk < 1
        ):
            raise ValueError(f"frames_per_chunk must be a positive int, got {frames_per_chunk!r}.")
        if not self.root.is_dir():
            raise FileNotFoundError(f"Dataset folder not found: {self.root}. Check data.root.")
        self.resolution = float(resolution)
        self.frames_per_chunk = frames_per_chunk
        floors = read_floor_maps(self.root)
        source = self.root / FLOOR_INFO_FILE
        source_text = str(source) if source.is_file() else f"the package copy of {FLOOR_INFO_FILE}"
        unknown = [env for env in self.envs if env not in floors]
        if unknown:
            raise DatasetFormatError(
                f"{len(unknown)} scenes have no floor geometry in {source_text}, e.g. {unknown[:3]}; "
                f"put a {FLOOR_INFO_FILE} with them in {self.root}."
            )
        self.floors = {env: floors[env] for env in self.envs}
        missing = [
            f"{path} ({_PRODUCERS[kind]})"
            for env in self.envs
            for kind, path in tour_files(self.root, env).items()
            if not path.is_file()
        ]
        if missing:
            raise FileNotFoundError(
                f"{len(missing)} whole-floor files missing under {self.root}:\n  "
                + "\n  ".join(missing[:6])
                + ("\n  ..." if len(missing) > 6 else "")
            )

    def __len__(self) -> int:
        return len(self.envs)

    def __getitem__(self, i: int) -> FloorTour:  # type: ignore[override]
        if isinstance(i, slice):
            raise TypeError("WholeFloorTours takes one scene index at a time, not a slice.")
        env = self.envs[i]
        return FloorTour(env, tour_files(self.root, env), self.floors[env], self.frames_per_chunk)

    def __repr__(self) -> str:
        return f"WholeFloorTours(root={str(self.root)!r}, envs={len(self.envs)}, res={self.resolution})"
