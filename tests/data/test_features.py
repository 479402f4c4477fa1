"""The two-stage pipeline's content-addressed feature store."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import pytest
import torch

from t4m.data.datamodule import SyntheticWorldDataModule
from t4m.data.features import (
    FeatureCrops,
    FeatureStore,
    StoreStats,
    file_digest,
    read_features,
    state_digest,
)
from tests.conftest import TINY_SIZES


def _frame_file(folder: Path, name: str, content: bytes) -> Path:
    path = folder / f"{name}.h5"
    path.write_bytes(content)
    return path


def test_state_digest_sees_every_value_and_key() -> None:
    state = {"w": torch.ones(2, 3), "n": torch.tensor(3)}
    assert state_digest(state) == state_digest({k: v.clone() for k, v in state.items()})
    assert state_digest(state) != state_digest({**state, "n": torch.tensor(4)})
    assert state_digest(state) != state_digest({"v": torch.ones(2, 3), "n": torch.tensor(3)})


def test_entries_are_written_once_and_found_by_content(tmp_path: Path) -> None:
    frames = _frame_file(tmp_path, "a", b"frames of crop a")
    store = FeatureStore(tmp_path / "cache", state_digest({"w": torch.ones(1)}))
    calls = []

    def compute() -> torch.Tensor:
        calls.append(1)
        return torch.arange(2 * 3 * 4 * 5, dtype=torch.float32).view(2, 3, 4, 5)

    entry = store.ensure(frames, compute)
    assert store.ensure(frames, compute) == entry and len(calls) == 1
    assert store.stats.files_written == 1 and store.stats.files_reused == 1
    assert store.stats.bytes_written == entry.stat().st_size == store.bytes_on_disk([frames])
    assert store.frames_on_disk([frames]) == 2 and torch.equal(read_features(entry, 1), compute()[:1])
    # the same bytes under another name share the entry; other bytes or another encoder do not
    twin = _frame_file(tmp_path, "twin", b"frames of crop a")
    assert store.entry(twin) == entry and file_digest(twin) == file_digest(frames)
    assert store.entry(_frame_file(tmp_path, "b", b"other frames")) != entry
    assert FeatureStore(tmp_path / "cache", state_digest({"w": torch.zeros(1)})).entry(frames) != entry


def test_stats_of_a_distributed_run_sum_the_shares_and_take_the_slowest_time() -> None:
    ranks = [StoreStats(2, 1, 300, 8, 4.0), StoreStats(1, 2, 100, 4, 6.5)]
    assert StoreStats.combined(ranks) == StoreStats(3, 3, 400, 12, 6.5)
    assert StoreStats.combined([]) == StoreStats()


def test_memo_and_half_precision(tmp_path: Path) -> None:
    frames = _frame_file(tmp_path, "a", b"abc")
    store = FeatureStore(tmp_path / "cache", "0123", dtype="float16")
    entry = store.ensure(frames, lambda: torch.full((1, 2, 2, 2), 0.5))
    store.save_memo()
    again = FeatureStore(tmp_path / "cache", "0123", dtype="float16")
    assert again.entry(frames) == entry and "float16" in str(entry)
    assert read_features(entry).dtype == torch.float32 and entry.stat().st_size < 200
    with pytest.raises(ValueError, match="frames"):
        read_features(entry, 3)
    with pytest.raises(ValueError, match="float32"):
        FeatureStore(tmp_path, "0123", dtype="int8")


def test_feature_crops_leave_the_images_unread(tiny_world: Path, tmp_path: Path) -> None:
    root = tmp_path / "synthetic_tiny"
    shutil.copytree(tiny_world, root)
    crops = SyntheticWorldDataModule(
        root, num_train=TINY_SIZES["train"], num_val=TINY_SIZES["val"], map_size=(100, 100)
    ).dataset("val")
    name, reference = crops.names[0], crops[0]
    stored = torch.randn(reference["depth"].shape[0], 8, 24, 32)
    store = FeatureStore(tmp_path / "cache", state_digest({"w": torch.ones(1)}))
    entry = store.ensure(crops.crop_path(name), lambda: stored)
    with h5py.File(crops.crop_path(name), "r+") as f:  # images unreadable from here on
        del f["rgb"]
    sample = FeatureCrops(crops, {n: entry for n in crops.names})[0]
    assert "rgb" not in sample and torch.equal(sample["features"], stored)
    for key in ("depth", "pose", "semmap", "observed", "intrinsics", "world_shift"):
        assert torch.equal(sample[key], reference[key]), key
