"""Dataset build: determinism, SMNet layout (names, shapes, dtypes), pose round trip, atomic splits."""

from __future__ import annotations

import filecmp
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from t4m.geometry import habitat_to_camera_to_world, smnet_intrinsics
from t4m.world import build as build_module
from t4m.world import build_world_dataset, dataset_is_complete, generate_split, get_preset, read_semmaps

SIZES = {"train": 3, "val": 2}


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_world_dataset(
        tmp_path_factory.mktemp("world") / "tiny", "tiny", sizes=SIZES, seed=0, progress=False
    )


def test_same_seed_same_bytes_other_seed_differs(built: Path, tmp_path: Path) -> None:
    again = build_world_dataset(tmp_path / "again", "tiny", "val", 2, seed=0, progress=False)
    other = build_world_dataset(tmp_path / "other", "tiny", "val", 2, seed=1, progress=False)
    names = json.loads((built / "splits.json").read_text())["val"]
    for name in names:
        file = Path("smnet_training_data") / f"{name}.h5"
        assert filecmp.cmp(built / file, again / file, shallow=False)
        with h5py.File(built / file) as a, h5py.File(other / file) as b:
            assert not np.array_equal(a["rgb"][()], b["rgb"][()])


def test_layout_names_shapes_and_dtypes(built: Path) -> None:
    spec = get_preset("tiny")
    splits = json.loads((built / "splits.json").read_text())
    assert splits == {
        "train": ["synth0000_0_0", "synth0000_0_1", "synth0000_0_2"],
        "val": ["synth8000_0_0", "synth8000_0_1"],
    }
    index = json.loads((built / "smnet_training_data_semmap.json").read_text())
    assert sorted(index) == sorted(f"{n}.h5" for names in splits.values() for n in names)
    t, h, w = spec.num_frames, spec.height, spec.width
    expected = {
        "rgb": ((t, h, w, 3), np.uint8),
        "depth": ((t, h, w), np.float32),
        "sensor_positions": ((t, 3), np.float32),
        "sensor_rotations": ((t, 4), np.float32),
        "map_world_shift": ((3,), np.float64),
        "semantic": ((t, h, w), np.uint8),
        "intrinsics": ((3, 3), np.float32),
    }
    for name in index:
        with h5py.File(built / "smnet_training_data" / name) as f:
            assert set(f.keys()) == set(expected)
            for key, (shape, dtype) in expected.items():
                assert f[key].shape == shape and f[key].dtype == dtype, key
            assert f.attrs["map_resolution"] == pytest.approx(0.05)
            depth = f["depth"][()]
            assert depth.min() >= 0.0 and depth.max() <= 1.0 and depth.max() > 0.05
            assert f["semantic"][()].max() < 13
            np.testing.assert_allclose(f["intrinsics"][()], spec.intrinsics().numpy())
    maps, masks = read_semmaps(built / "smnet_training_data_semmap.h5")
    assert maps.shape == (5, 100, 100) and maps.dtype == np.int32
    assert masks.shape == (5, 100, 100) and masks.dtype == bool
    world = json.loads((built / "world.json").read_text())
    assert world["preset"]["name"] == "tiny" and world["splits"]["train"] == {"num_samples": 3, "seed": 0}


def test_files_match_the_generated_crops_and_poses_round_trip(built: Path) -> None:
    index = json.loads((built / "smnet_training_data_semmap.json").read_text())
    maps, masks = read_semmaps(built / "smnet_training_data_semmap.h5")
    for crop in generate_split("tiny", "val", 2, seed=0):
        row = index.index(f"{crop.name}.h5")
        assert np.array_equal(maps[row], crop.semmap.numpy()) and np.array_equal(
            masks[row], crop.observed.numpy()
        )
        with h5py.File(built / "smnet_training_data" / f"{crop.name}.h5") as f:
            pose = habitat_to_camera_to_world(
                torch.from_numpy(f["sensor_positions"][()]), torch.from_numpy(f["sensor_rotations"][()])
            )
            torch.testing.assert_close(pose, crop.pose, atol=1e-5, rtol=0)
            np.testing.assert_allclose(f["depth"][()] * 10.0, crop.depth.numpy(), rtol=1e-6, atol=1e-6)
            assert np.array_equal(f["semantic"][()], crop.label.numpy())
            np.testing.assert_array_equal(f["map_world_shift"][()], crop.world_shift.numpy())


def test_dataset_is_complete(built: Path, tmp_path: Path) -> None:
    assert dataset_is_complete(built, "tiny")
    assert dataset_is_complete(built, "tiny", sizes=SIZES)
    assert not dataset_is_complete(built, "tiny", sizes={"train": 4})
    assert not dataset_is_complete(built, "paper")
    assert not dataset_is_complete(tmp_path / "missing", "tiny")
    partial = build_world_dataset(tmp_path / "partial", "tiny", "train", 1, seed=0, progress=False)
    assert not dataset_is_complete(partial, "tiny")  # val missing
    (partial / "smnet_training_data" / "synth0000_0_0.h5").unlink()
    assert not dataset_is_complete(partial, "tiny", sizes={"train": 1})


def test_interrupted_build_leaves_no_finished_split(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = build_world_dataset(tmp_path / "root", "tiny", "val", 1, seed=0, progress=False)
    calls = []

    def crash(*args, **kwargs):
        calls.append(1)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    original = build_module.generate_crop
    monkeypatch.setattr(build_module, "generate_crop", crash)
    with pytest.raises(KeyboardInterrupt):
        build_world_dataset(root, "tiny", "train", 3, seed=0, progress=False)
    assert not dataset_is_complete(root, "tiny", sizes={"train": 3})
    assert dataset_is_complete(root, "tiny", sizes={"val": 1})  # the finished split is untouched
    assert sorted(p.name for p in (root / "smnet_training_data").iterdir()) == ["synth8000_0_0.h5"]
    assert not list(root.glob(".staging-*"))


def test_rebuilding_a_split_replaces_its_rows(tmp_path: Path) -> None:
    root = build_world_dataset(
        tmp_path / "root", "tiny", sizes={"train": 2, "val": 1}, seed=0, progress=False
    )
    build_world_dataset(root, "tiny", "val", 2, seed=3, progress=False)
    index = json.loads((root / "smnet_training_data_semmap.json").read_text())
    assert index == ["synth0000_0_0.h5", "synth0000_0_1.h5", "synth8000_0_0.h5", "synth8000_0_1.h5"]
    assert read_semmaps(root / "smnet_training_data_semmap.h5")[0].shape[0] == 4
    assert dataset_is_complete(root, "tiny", sizes={"train": 2, "val": 2})
    with pytest.raises(ValueError, match="preset"):
        build_world_dataset(root, "paper", "val", 1, progress=False)


def test_splits_use_different_scenes() -> None:
    train = next(iter(generate_split("tiny", "train", 1, seed=0)))
    val = next(iter(generate_split("tiny", "val", 1, seed=0)))
    assert not torch.equal(train.rgb, val.rgb)
    with pytest.raises(ValueError, match="split"):
        next(iter(generate_split("tiny", "holdout", 1, seed=0)))


def test_presets_follow_the_brief() -> None:
    tiny, paper = get_preset("tiny"), get_preset("paper")
    assert (tiny.num_frames, tiny.height, tiny.width, tiny.map_size, tiny.resolution) == (
        4,
        96,
        128,
        (100, 100),
        0.05,
    )
    assert (paper.num_frames, paper.height, paper.width, paper.map_size, paper.resolution) == (
        20,
        480,
        640,
        (250, 250),
        0.02,
    )
    torch.testing.assert_close(paper.intrinsics(), smnet_intrinsics())
    assert tiny.sizes == {"train": 160, "val": 32}
