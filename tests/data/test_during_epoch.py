"""Reading during an epoch: a crop corrupted after the check, skip_bad counting, the resumable loader."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import TensorDataset

from t4m.cli.train import train
from t4m.data.datamodule import CropsDataModule
from t4m.data.loading import CropLoader, EpochSampler, SkipUnreadable, collate_crops
from t4m.data.smnet import DatasetFormatError, SMNetCrops
from t4m.layout import CROPS_DIR
from tests.conftest import TINY_SIZES, compose_config


@pytest.fixture
def world(tiny_world: Path, tmp_path: Path) -> Path:
    root = tmp_path / "world"
    shutil.copytree(tiny_world, root)
    return root


def _one_epoch(world: Path, output_dir: Path, bad_crop: Path, *extra: str) -> list[str]:
    """One epoch over all six training crops (three batches of two); ``bad_crop`` is corrupted when
    training starts, after ``data.skip_bad``'s check has passed it."""
    return [
        f"data.root={world}",
        f"data.num_train={TINY_SIZES['train']}",
        f"data.num_val={TINY_SIZES['val']}",
        "data.batch_size=2",
        "data.frames=2",
        f"paths.output_dir={output_dir}",
        "trainer.max_epochs=1",
        "+trainer.limit_val_batches=1",
        "+trainer.num_sanity_val_steps=0",
        "logger=csv",
        "callbacks=none",
        "+callbacks.corrupt._target_=tests.training.probes.CorruptFile",
        f"+callbacks.corrupt.path={bad_crop}",
        *extra,
    ]


def _run(overrides: list[str]) -> dict:
    return train(compose_config("train", overrides))


def _train_crop(world: Path, k: int) -> Path:
    return world / CROPS_DIR / f"{json.loads((world / 'splits.json').read_text())['train'][k]}.h5"


def test_crop_corrupted_after_the_check_stops_the_epoch_naming_it(world: Path, tmp_path: Path) -> None:
    bad = _train_crop(world, 3)
    with pytest.raises(DatasetFormatError, match=rf"Cannot read {bad}"):
        _run(_one_epoch(world, tmp_path / "run", bad))


def test_skip_bad_skips_a_crop_corrupted_after_the_check_and_counts_it(world: Path, tmp_path: Path) -> None:
    bad = _train_crop(world, 3)
    with pytest.warns(UserWarning, match=rf"skipped 1 unreadable training crop.*{bad.name}"):
        results = _run(_one_epoch(world, tmp_path / "run", bad, "data.skip_bad=true"))
    assert "miou" in results
    rows = list(csv.DictReader((tmp_path / "run" / "csv" / "version_0" / "metrics.csv").open()))
    counts = [float(r["data/skipped_crops"]) for r in rows if r.get("data/skipped_crops")]
    assert counts == [1.0]


def test_skip_unreadable_turns_read_errors_into_records(world: Path) -> None:
    names = json.loads((world / "splits.json").read_text())["train"][:2]
    bad = world / CROPS_DIR / f"{names[1]}.h5"
    bad.write_bytes(bad.read_bytes()[:100])  # truncated
    samples = [SkipUnreadable(SMNetCrops(world, names))[i] for i in range(2)]
    batch, skipped = collate_crops(samples)
    assert batch["rgb"].shape[0] == 1 and [s.name for s in skipped] == [names[1]]
    assert str(bad) in skipped[0].error
    assert collate_crops(samples[1:])[0] is None


def test_non_unit_quaternion_in_a_crop_is_refused_naming_file_and_frame(world: Path) -> None:
    names = json.loads((world / "splits.json").read_text())["train"][:1]
    path = world / CROPS_DIR / f"{names[0]}.h5"
    with h5py.File(path, "r+") as f:
        rotations = np.asarray(f["sensor_rotations"])
        rotations[2] *= 1.5
        del f["sensor_rotations"]
        f.create_dataset("sensor_rotations", data=rotations)
    with pytest.raises(DatasetFormatError, match=rf"{path.name}.*frame 2 has norm 1\.5"):
        SMNetCrops(world, names)[0]


def test_loader_resumes_mid_epoch_with_the_batches_it_would_have_drawn() -> None:
    data = TensorDataset(torch.arange(10))
    order = [b[0].tolist() for b in _loader(data, epoch=3)]
    resumed = _loader(data, epoch=3)
    resumed.load_state_dict({"epoch": 3, "batches": 2})
    assert [b[0].tolist() for b in resumed] == order[2:]
    assert resumed.state_dict() == {"epoch": 3, "batches": len(order)}
    other = _loader(data, epoch=4)
    other.load_state_dict({"epoch": 3, "batches": 2})  # saved at the end of an epoch: the next one is whole
    assert len(list(other)) == len(order)
    assert order != [b[0].tolist() for b in _loader(data, epoch=4)]  # each epoch has its own order


def _loader(data: TensorDataset, epoch: int) -> CropLoader:
    sampler = EpochSampler(data, seed=7)
    sampler.set_epoch(epoch)
    return CropLoader(
        data, batch_size=3, sampler=sampler, collate_fn=lambda b: (torch.utils.data.default_collate(b), [])
    )


def test_train_loader_shards_and_orders_by_seed_and_epoch(tiny_world: Path) -> None:
    module = CropsDataModule(tiny_world, map_size=(100, 100), batch_size=1)
    loader = module.train_dataloader()
    assert isinstance(loader.sampler, EpochSampler) and loader.sampler.num_replicas == 1
    first = [batch["name"][0] for batch in loader]
    assert sorted(first) == sorted(module.crop_names("train"))
    assert first == [batch["name"][0] for batch in module.train_dataloader()]  # same seed, same epoch
