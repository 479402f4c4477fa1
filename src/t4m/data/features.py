"""The two-stage pipeline's offline features: a content-addressed store on disk and a dataset serving them.

SMNet's two-stage training (paper Table 3) encodes every frame once with a frozen egocentric encoder, keeps
the features on disk and trains the memory and decoder on them. :class:`FeatureStore` is that disk cache:

    {root}/{encoder digest}/{frame-file digest}.npy      (T, C, h, w) features of every frame of the file
    {root}/frame_digests.json                            memo: resolved path -> [size, mtime_ns, digest]

An entry's name is the SHA-256 of the frame file's bytes, in the folder of the encoder weights' digest
(:func:`state_digest`), so a run with the same encoder on the same files finds its features again and any
change to either gives new entries. The memo only saves re-hashing unchanged files (same size and
modification time). :class:`FeatureCrops` wraps a crop dataset so that its samples carry ``features``
instead of ``rgb``.

This module stores and reads tensors; it never builds or runs a model (:mod:`t4m.training.offline` does).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from t4m.layout import Sample

__all__ = ["FEATURE_DTYPES", "FeatureCrops", "FeatureStore", "StoreStats", "file_digest", "state_digest"]

FEATURE_DTYPES: tuple[str, ...] = ("float32", "float16")
"""How features may be stored: float32 (exactly what the encoder computed) or float16 (half the bytes)."""
MEMO_FILE = "frame_digests.json"
_READ_BLOCK = 1 << 22


def state_digest(state: Mapping[str, Tensor]) -> str:
    """SHA-256 (hex) of a state dict: every key, dtype, shape and value, in key order.

    Args:
        state: ``{name: tensor}``, e.g. a frozen encoder's ``state_dict()`` (parameters and buffers, so
            batch-norm statistics count too).
    """
    digest = hashlib.sha256()
    for key in sorted(state):
        value = state[key].detach().cpu().contiguous()
        digest.update(f"{key}|{value.dtype}|{tuple(value.shape)}|".encode())
        digest.update(value.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(_READ_BLOCK), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass
class StoreStats:
    """What a :class:`FeatureStore` did in this process.

    Attributes:
        files_written: entries written (frame files encoded).
        files_reused: entries found on disk and not written again.
        bytes_written: bytes of the entries written.
        frames_written: frames in the entries written.
        seconds: wall time spent hashing, encoding and writing (:meth:`FeatureStore.ensure`).
    """

    files_written: int = 0
    files_reused: int = 0
    bytes_written: int = 0
    frames_written: int = 0
    seconds: float = 0.0

    @classmethod
    def combined(cls, per_process: Sequence[StoreStats]) -> StoreStats:
        """The stats of a distributed run from each process's: counts summed (each process stores its own
        share of the frame files), ``seconds`` the largest (the processes store at the same time)."""
        return cls(
            files_written=sum(s.files_written for s in per_process),
            files_reused=sum(s.files_reused for s in per_process),
            bytes_written=sum(s.bytes_written for s in per_process),
            frames_written=sum(s.frames_written for s in per_process),
            seconds=max((s.seconds for s in per_process), default=0.0),
        )


class FeatureStore:
    """Content-addressed features of frame files, for one encoder (see the module docstring).

    Args:
        root: the cache folder (shared by encoders and datasets; entries never collide).
        encoder_digest: :func:`state_digest` of the encoder that computes the features.
        dtype: ``"float32"`` or ``"float16"``; part of the entry's address (the two never mix).
    """

    def __init__(self, root: str | Path, encoder_digest: str, dtype: str = "float32") -> None:
        if dtype not in FEATURE_DTYPES:
            raise ValueError(f"feature dtype must be one of {FEATURE_DTYPES}, got {dtype!r}.")
        if not encoder_digest:
            raise ValueError("encoder_digest is empty: pass state_digest(encoder.state_dict()).")
        self.root = Path(root)
        self.dtype = dtype
        self.folder = self.root / f"{encoder_digest[:24]}-{dtype}"
        self.stats = StoreStats()
        self._memo: dict[str, list[Any]] | None = None

    # -- addresses ---------------------------------------------------------------------------------------

    def _memo_table(self) -> dict[str, list[Any]]:
        if self._memo is None:
            try:
                self._memo = json.loads((self.root / MEMO_FILE).read_text())
            except (OSError, ValueError):
                self._memo = {}
        return self._memo

    def digest_of(self, frame_file: str | Path) -> str:
        """The content digest of ``frame_file`` (from the memo when its size and mtime are unchanged)."""
        path = Path(frame_file).resolve()
        try:
            stat = path.stat()
        except OSError as err:
            raise FileNotFoundError(f"frame file {path} not found: {err}") from err
        memo = self._memo_table()
        known = memo.get(str(path))
        if known is not None and known[:2] == [stat.st_size, stat.st_mtime_ns]:
            return str(known[2])
        digest = file_digest(path)
        memo[str(path)] = [stat.st_size, stat.st_mtime_ns, digest]
        return digest

    def save_memo(self) -> None:
        """Write the digest memo (atomically) so that a later run skips hashing unchanged files."""
        if self._memo is None:
            return
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / MEMO_FILE
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self._memo, indent=0, sort_keys=True))
        os.replace(tmp, path)

    def entry(self, frame_file: str | Path) -> Path:
        """The ``.npy`` path of ``frame_file``'s features (whether or not it exists yet)."""
        return self.folder / f"{self.digest_of(frame_file)[:32]}.npy"

    # -- reading and writing -----------------------------------------------------------------------------

    def ensure(self, frame_file: str | Path, compute: Callable[[], Tensor]) -> Path:
        """The entry of ``frame_file``: reused when stored (``stats.files_reused``), else ``compute()`` gives
        the (T, C, h, w) features of all its frames and they are written (:meth:`write`)."""
        with self.timed():
            path = self.entry(frame_file)
            if path.is_file():
                self.stats.files_reused += 1
                return path
            return self.write(frame_file, compute())

    def write(self, frame_file: str | Path, features: Tensor) -> Path:
        """Store ``features`` (T, C, h, w) of every frame of ``frame_file`` (atomically: temp file + rename).

        Returns:
            The entry's path.
        """
        if features.ndim != 4:
            raise ValueError(f"features must be (T, C, h, w), got shape {tuple(features.shape)}.")
        path = self.entry(frame_file)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npy")
        np.save(tmp, features.detach().cpu().to(getattr(torch, self.dtype)).numpy())
        os.replace(tmp, path)
        self.stats.files_written += 1
        self.stats.frames_written += int(features.shape[0])
        self.stats.bytes_written += path.stat().st_size
        return path

    def timed(self) -> _Timer:
        """A context manager adding its wall time to ``stats.seconds``."""
        return _Timer(self.stats)

    def bytes_on_disk(self, frame_files: Sequence[str | Path]) -> int:
        """Bytes of the stored entries of ``frame_files`` (the storage the pipeline needs for them)."""
        return sum(self.entry(f).stat().st_size for f in frame_files if self.entry(f).is_file())

    def frames_on_disk(self, frame_files: Sequence[str | Path]) -> int:
        """Frames held by the stored entries of ``frame_files``."""
        return sum(int(read_header(self.entry(f))[0]) for f in frame_files if self.entry(f).is_file())


class _Timer:
    def __init__(self, stats: StoreStats) -> None:
        self.stats = stats

    def __enter__(self) -> _Timer:
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stats.seconds += time.perf_counter() - self.start


def read_header(path: Path) -> tuple[int, ...]:
    """The shape of a stored ``.npy`` entry, without reading its data."""
    return tuple(np.load(path, mmap_mode="r").shape)


def read_features(path: Path, frames: int | None = None) -> Tensor:
    """The first ``frames`` (all: None) frames of a stored entry as float32 (T, C, h, w)."""
    stored = np.load(path, mmap_mode="r")
    if frames is not None and stored.shape[0] < frames:
        raise ValueError(f"{path} holds features of {stored.shape[0]} frames, {frames} were asked for.")
    return torch.from_numpy(np.array(stored[:frames], dtype=np.float32))


class FeatureCrops(Dataset):
    """A crop dataset whose samples carry the stored ``features`` (T, C, h, w) float32 in place of ``rgb``.

    Args:
        crops: a crop dataset with ``names``, ``crop_path(name)`` and ``read(i, rgb=False)`` (e.g.
            :class:`t4m.data.smnet.SMNetCrops`); its samples keep depth, pose, maps and precomputed indices,
            and their images are not read.
        entries: ``{crop name: stored entry path}`` (:meth:`FeatureStore.entry` of each crop file); every
            crop of ``crops`` needs one.
    """

    def __init__(self, crops: Any, entries: Mapping[str, Path]) -> None:
        missing = [name for name in crops.names if name not in entries or not Path(entries[name]).is_file()]
        if missing:
            raise FileNotFoundError(
                f"{len(missing)} of {len(crops.names)} crops have no stored features (e.g. {missing[:3]}); "
                "the two-stage pipeline writes them before training (SMNetTask.on_fit_start)."
            )
        self.crops = crops
        self.entries = dict(entries)

    def __len__(self) -> int:
        return len(self.crops)

    def __getitem__(self, i: int) -> Sample:
        sample: Sample = self.crops.read(i, rgb=False)  # a fresh dict per call
        sample["features"] = read_features(self.entries[self.crops.names[i]], sample["depth"].shape[0])
        return sample
