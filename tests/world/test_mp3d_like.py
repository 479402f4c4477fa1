"""The Matterport3D-like fixture writer: SMNet's published layout, crop placement and the maxH rules."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from t4m.cli.data import main
from t4m.geometry import depth_to_world_points, smnet_intrinsics
from t4m.layout import read_frames
from t4m.world.mp3d_like import mp3d_like_is_complete, write_mp3d_like
from tests.conftest import MP3D_LIKE

TRAIN, VAL, TEST = "synth0000_0", "synth8000_0", "synth9000_0"
CROPS = [f"{env}_{k}" for env in (TRAIN, VAL) for k in range(2)]


def _json(root: Path, name: str) -> object:
    return json.loads((root / name).read_text())


def _shapes(path: Path) -> dict[str, tuple[tuple[int, ...], str]]:
    with h5py.File(path, "r") as f:
        return {key: (f[key].shape, f[key].dtype.str) for key in f}


def test_layout_files_shapes_and_dtypes(mp3d_like: Path) -> None:
    root = mp3d_like
    assert _json(root, "envs_splits.json") == {
        "envs": [TRAIN, VAL, TEST],
        "train_envs": [TRAIN],
        "val_envs": [VAL],
        "test_envs": [TEST],
    }
    assert _json(root, "smnet_training_data_semmap.json") == [f"{n}.h5" for n in CROPS]
    assert sorted(p.stem for p in (root / "smnet_training_data").glob("*.h5")) == CROPS
    frames, image, cells = 8, (96, 128), (100, 100)
    for name in CROPS:
        shapes = _shapes(root / "smnet_training_data" / f"{name}.h5")
        assert shapes == {  # the published crop datasets, SMNet's intrinsics, plus the frames' labels
            "rgb": ((frames, *image, 3), "|u1"),
            "semantic": ((frames, *image), "|u1"),
            "depth": ((frames, *image), "<f4"),
            "sensor_positions": ((frames, 3), "<f4"),
            "sensor_rotations": ((frames, 4), "<f4"),
            "projection_indices": ((frames, *image, 3), "<f4"),
            "masks_outliers": ((frames, *image), "|b1"),
        }
        split = "train" if name.startswith(TRAIN) else "val"
        assert _shapes(root / f"smnet_training_data_maxHIndices_{split}" / f"{name}.h5") == {
            "indices": ((frames, cells[0] * cells[1]), "<i4"),
            "masks_outliers": ((frames, *image), "|b1"),
        }
    assert _shapes(root / "smnet_training_data_semmap.h5") == {
        "semantic_maps": ((4, *cells), "<i4"),
        "observed_masks": ((4, *cells), "|b1"),
    }
    floors = _json(root, "semmap_GT_info.json")
    assert sorted(floors) == [TRAIN, VAL, TEST]
    for env, info in floors.items():
        width, one, height = info["dim"]
        assert one == 1 and height >= 100 and width >= 100 and info["y_min_value"] == 0.0
        assert _shapes(root / "semmap" / f"{env}.h5") == {"map_semantic": ((height, width), "<i4")}
        assert _shapes(root / "observed_masks" / f"{env}.h5") == {"observed_map": ((height, width), "|b1")}
        assert _shapes(root / "tours" / f"{env}.h5") == {
            "rgb": ((12, *image, 3), "|u1"),
            "semantic": ((12, *image), "|u1"),
            "depth": ((12, *image), "<f4"),
            "sensor_positions": ((12, 3), "<f4"),
            "sensor_rotations": ((12, 4), "<f4"),
        }
    with h5py.File(root / "observed_masks" / f"{TEST}.h5", "r") as f:
        assert 0.02 < f["observed_map"][()].mean() < 0.9  # the tour sees a good part of the floor
    assert mp3d_like_is_complete(root, **MP3D_LIKE)
    assert not mp3d_like_is_complete(root, **{**MP3D_LIKE, "seed": 1})


def test_crops_sit_on_the_floor_grid(mp3d_like: Path) -> None:
    root = mp3d_like
    info = _json(root, "info_training_data_crops.json")
    floors = _json(root, "semmap_GT_info.json")
    index = _json(root, "smnet_training_data_semmap.json")
    with h5py.File(root / "smnet_training_data_semmap.h5", "r") as f:
        maps, masks = f["semantic_maps"][()], f["observed_masks"][()]
    assert sorted(info) == sorted(index)
    for row, file in enumerate(index):
        env = "_".join(file.split("_")[:2])
        min_y, max_y, min_x, max_x = info[file]["dim"]
        width, _, height = floors[env]["dim"]
        assert (max_y - min_y + 1, max_x - min_x + 1) == (100, 100)  # max inclusive, as build_crops
        assert min_y >= 0 and max_y < height and min_x >= 0 and max_x < width
        with h5py.File(root / "semmap" / f"{env}.h5", "r") as f:
            floor = f["map_semantic"][()]
        np.testing.assert_array_equal(maps[row], floor[min_y : max_y + 1, min_x : max_x + 1])
        assert 0.05 < masks[row].mean() < 0.9 and (maps[row][masks[row]] > 0).mean() > 0.03


def test_projection_indices_are_world_points_of_the_stored_frames(mp3d_like: Path) -> None:
    path = mp3d_like / "smnet_training_data" / f"{CROPS[0]}.h5"
    with h5py.File(path, "r") as f:
        frames = read_frames(f)
        points = torch.from_numpy(f["projection_indices"][()])
        no_depth = torch.from_numpy(f["masks_outliers"][()])
    expected = depth_to_world_points(frames["depth"][None], smnet_intrinsics(96, 128), frames["pose"][None])[
        0
    ]
    assert torch.equal(points, expected)
    assert torch.equal(no_depth, frames["depth"] == 0)


def test_rewrite_is_deterministic_and_refuses_foreign_folders(tmp_path: Path) -> None:
    options = {"envs": {"test": 1}, "tour_frames": 2}
    first = write_mp3d_like(tmp_path / "a", **options)
    second = write_mp3d_like(tmp_path / "b", **options)
    for name in ("tours/synth9000_0.h5", "semmap/synth9000_0.h5", "observed_masks/synth9000_0.h5"):
        with h5py.File(first / name, "r") as f, h5py.File(second / name, "r") as g:
            assert all(np.array_equal(f[key][()], g[key][()]) for key in f)
    write_mp3d_like(first, **{**options, "tour_frames": 3})  # a folder it wrote is replaced
    with h5py.File(first / "tours" / "synth9000_0.h5", "r") as f:
        assert f["rgb"].shape[0] == 3
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="did not write"):
        write_mp3d_like(tmp_path / "other", **options)
    with pytest.raises(ValueError, match="unknown split"):
        write_mp3d_like(tmp_path / "c", envs={"holdout": 1})


def test_cli_synth_mp3d(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "mp3d"
    argv = ["synth-mp3d", str(root), "--train", "0", "--val", "0", "--tour-frames", "2"]
    assert main(argv) == 0
    assert "wrote 1 scene (0 crops" in capsys.readouterr().out
    assert main(argv) == 0
    assert "already holds" in capsys.readouterr().out
    assert main(["check", str(root)]) == 0
    assert main(["synth-mp3d", str(root), "--preset", "huge"]) == 2
