"""``data.augment.enabled=true`` on every training data config: it composes, and the synthetic world's data
module augments training batches (a fast_dev_run trains with it)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import hydra
import pytest
import torch
from torch.utils.data import default_collate

from t4m.cli.train import train
from t4m.data.augment import PhotometricAugment
from t4m.data.datamodule import SyntheticWorldDataModule
from tests.conftest import TINY_SIZES, compose_config, tiny_overrides

TRAINING_DATA = ["synthetic_tiny", "synthetic_paper", "mp3d", "mp3d_fixture"]
"""The data configs t4m-train fits on (replica is test-only: nothing of it is trained on)."""


@pytest.mark.parametrize("data", TRAINING_DATA)
def test_augment_composes_for_every_training_data_config(data: str, tmp_path: Path) -> None:
    base = [f"data={data}", f"paths.data_dir={tmp_path}", f"paths.output_dir={tmp_path}"]
    assert compose_config("train", base).data.augment.enabled is False  # off by default: the published recipe
    cfg = compose_config("train", [*base, "data.augment.enabled=true"])
    module = hydra.utils.instantiate(cfg.data)
    assert isinstance(module.augment, PhotometricAugment)


def test_the_synthetic_world_augments_training_batches_only(tiny_world: Path) -> None:
    augment = {
        "enabled": True,
        "color_jitter": {"p": 1.0, "brightness": 0.3},
        "noise": {"p": 1.0, "std": 0.05},
    }
    module = SyntheticWorldDataModule(
        tiny_world, num_train=TINY_SIZES["train"], map_size=(100, 100), augment=augment
    )
    crops = module.dataset("train")
    batch = default_collate([crops[0], crops[1]])
    module.trainer = SimpleNamespace(training=False)  # validation: untouched
    assert module.on_after_batch_transfer(batch, 0) is batch
    module.trainer = SimpleNamespace(training=True)
    torch.manual_seed(0)
    out = module.on_after_batch_transfer(batch, 0)
    assert out["rgb"].dtype == torch.uint8 and not torch.equal(out["rgb"], batch["rgb"])
    assert all(out[key] is batch[key] for key in ("depth", "pose", "semmap", "observed"))


def test_fast_dev_run_with_augmentation(tiny_world: Path, tmp_path: Path) -> None:
    overrides = [*tiny_overrides(tiny_world, tmp_path), "data.augment.enabled=true"]
    results = train(compose_config("train", overrides))
    assert 0.0 <= float(results["acc"]) <= 1.0
