"""The SMNet-layout reader and the datamodule on a generated world."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from t4m.data.datamodule import CropsDataModule
from t4m.data.smnet import SMNetCrops
from t4m.geometry import MapProjector


def test_sample_has_the_documented_keys_shapes_and_units(tiny_world: Path) -> None:
    crops = CropsDataModule(tiny_world, map_size=(100, 100)).dataset("train")
    sample = crops[0]
    assert sample["rgb"].shape == (4, 3, 96, 128) and sample["rgb"].dtype == torch.uint8
    assert sample["depth"].shape == (4, 96, 128) and sample["depth"].dtype == torch.float32
    assert 0.0 < float(sample["depth"].max()) <= 10.0  # metres, not Habitat's [0, 1]
    assert sample["pose"].shape == (4, 4, 4)
    assert torch.allclose(sample["pose"][:, 1, 3], torch.full((4,), 1.25), atol=1e-4)  # sensor height
    assert sample["intrinsics"].shape == (3, 3) and sample["world_shift"].shape == (3,)
    assert sample["semmap"].shape == (100, 100) and sample["observed"].dtype == torch.bool
    assert sample["semantic"].shape == (4, 96, 128)


def test_stored_observed_mask_equals_online_projection(tiny_world: Path) -> None:
    sample = CropsDataModule(tiny_world, map_size=(100, 100)).dataset("val")[0]
    projection = MapProjector((100, 100), resolution=0.05)(
        sample["depth"][None], sample["intrinsics"], sample["pose"][None], sample["world_shift"][None]
    )
    agree = (projection.observed[0] == sample["observed"]).float().mean()
    assert agree > 0.999


def test_frames_option_reads_leading_frames(tiny_world: Path) -> None:
    names = json.loads((tiny_world / "splits.json").read_text())["train"]
    sample = SMNetCrops(tiny_world, names, frames=2)[0]
    assert sample["rgb"].shape[0] == 2 and sample["pose"].shape[0] == 2
    with pytest.raises(Exception, match="frames"):
        SMNetCrops(tiny_world, names, frames=9)[0]


def test_missing_pieces_raise_clear_errors(tiny_world: Path, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"splits\.json"):
        CropsDataModule(tmp_path).dataset("train")
    with pytest.raises(KeyError, match="has"):
        CropsDataModule(tiny_world, map_size=(100, 100)).dataset("nope")
    with pytest.raises(ValueError, match="map_size"):
        CropsDataModule(tiny_world, map_size=(250, 250)).dataset("train")
    broken = tmp_path / "broken"
    shutil.copytree(tiny_world, broken)
    name = json.loads((broken / "splits.json").read_text())["train"][0]
    (broken / "smnet_training_data" / f"{name}.h5").unlink()
    with pytest.raises(FileNotFoundError, match=name):
        CropsDataModule(broken, map_size=(100, 100)).dataset("train")[0]


def test_skip_bad_leaves_out_and_counts_broken_crops(tiny_world: Path, tmp_path: Path) -> None:
    import h5py

    root = tmp_path / "world"
    shutil.copytree(tiny_world, root)
    names = json.loads((root / "splits.json").read_text())["train"]
    with h5py.File(root / "smnet_training_data" / f"{names[0]}.h5", "r+") as f:
        depth = f["depth"][...]
        depth[0, 0, 0] = float("nan")
        f["depth"][...] = depth
    module = CropsDataModule(root, map_size=(100, 100), skip_bad=True)
    with pytest.warns(UserWarning, match="skipping 1 of"):
        crops = module.dataset("train")
    assert len(crops) == len(names) - 1 and module.skipped["train"] == [names[0]]
    assert len(CropsDataModule(root, map_size=(100, 100)).dataset("train")) == len(names)


def test_skip_bad_cannot_skip_a_broken_ground_truth_file(tiny_world: Path, tmp_path: Path) -> None:
    root = tmp_path / "world"
    shutil.copytree(tiny_world, root)
    (root / "smnet_training_data_semmap.h5").write_bytes(b"not an hdf5 file")
    with pytest.raises(ValueError, match="no crop can be skipped"):
        CropsDataModule(root, map_size=(100, 100), skip_bad=True).dataset("train")
