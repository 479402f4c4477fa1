"""Preemption and resume: SIGTERM mid-epoch, ckpt_path=last; a resumed run equals an uninterrupted one."""

from __future__ import annotations

import functools
import json
import pickle
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from t4m.cli.train import train
from t4m.compat.formats import read_lightning_checkpoint
from t4m.training.callbacks import NonFiniteLossError
from tests.conftest import TINY_SIZES, compose_config


def metrics(run_dir: Path) -> str:
    """The run's ``metrics.json`` without the ``resources/`` measurements (wall-clock times and memory, which
    no rerun repeats), as canonical text: NaN (the IoU of a class absent from val) equals itself as text."""
    values = json.loads((run_dir / "metrics.json").read_text())
    return json.dumps({k: v for k, v in values.items() if not k.startswith("resources/")}, sort_keys=True)


def short_run(world: Path, output_dir: Path, *extra: str) -> list[str]:
    """Three epochs of two one-crop batches of two frames (one val batch each) on the tiny world,
    deterministic, on the CPU."""
    return [
        f"data.root={world}",
        f"data.num_train={TINY_SIZES['train']}",
        f"data.num_val={TINY_SIZES['val']}",
        "data.batch_size=1",
        "data.frames=2",
        f"paths.log_dir={output_dir.parent}",
        f"paths.output_dir={output_dir}",
        "trainer.max_epochs=3",
        "+trainer.limit_train_batches=2",
        "+trainer.limit_val_batches=1",
        "+trainer.num_sanity_val_steps=0",
        "trainer.deterministic=true",
        "logger=csv",
        "callbacks.progress_bar=null",
        "callbacks.map_snapshot=null",
        *extra,
    ]


def run(overrides: list[str]) -> dict:
    return train(compose_config("train", overrides))


def weights(path: Path) -> dict[str, torch.Tensor]:
    return read_lightning_checkpoint(path)["state_dict"]


@pytest.fixture(scope="module")
def uninterrupted(tiny_world: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("resume") / "uninterrupted"
    run(short_run(tiny_world, out))
    return out


def test_sigterm_in_epoch_two_then_resume_equals_uninterrupted(
    tiny_world: Path, tmp_path: Path, uninterrupted: Path
) -> None:
    out = tmp_path / "interrupted"
    signal_at = "+callbacks.signal._target_=tests.training.probes.SendSignal"
    with pytest.raises(SystemExit) as stopped:
        run(short_run(tiny_world, out, signal_at, "+callbacks.signal.epoch=1", "+callbacks.signal.batch=0"))
    assert stopped.value.code == 128 + 15
    saved = read_lightning_checkpoint(out / "checkpoints" / "last.ckpt")
    assert (saved["epoch"], saved["global_step"]) == (1, 3)  # written after batch 0 of epoch 1
    assert not (out / "metrics.json").exists()

    run(short_run(tiny_world, out, "ckpt_path=last"))
    resumed, reference = (
        weights(out / "checkpoints" / "last.ckpt"),
        weights(uninterrupted / "checkpoints" / "last.ckpt"),
    )
    assert resumed.keys() == reference.keys()
    different = [k for k in reference if not torch.equal(resumed[k], reference[k])]
    assert not different, f"{len(different)} tensors differ, e.g. {different[:3]}"  # bitwise
    assert metrics(out) == metrics(uninterrupted)


def test_seeded_deterministic_runs_give_identical_metrics(
    tiny_world: Path, tmp_path: Path, uninterrupted: Path
) -> None:
    again = tmp_path / "again"
    run(short_run(tiny_world, again))
    assert metrics(again) == metrics(uninterrupted)
    first, second = (
        weights(uninterrupted / "checkpoints" / "last.ckpt"),
        weights(again / "checkpoints" / "last.ckpt"),
    )
    assert all(torch.equal(first[k], second[k]) for k in first)


def test_non_finite_loss_stops_naming_step_and_crops_and_keeps_the_last_good_checkpoint(
    tiny_world: Path, tmp_path: Path
) -> None:
    out = tmp_path / "nan"
    poison = ["+callbacks.poison._target_=tests.training.probes.PoisonWeights", "+callbacks.poison.epoch=1"]
    with pytest.raises(NonFiniteLossError) as stopped:
        run(short_run(tiny_world, out, *poison, "+callbacks.poison.batch=1"))
    message = str(stopped.value)
    assert "global step 3 (epoch 1, batch 1)" in message
    assert f"{tiny_world}/smnet_training_data/synth" in message and ".h5" in message
    last = read_lightning_checkpoint(out / "checkpoints" / "last.ckpt")  # epoch 0's, the last good one
    assert last["global_step"] == 2
    assert all(bool(torch.isfinite(t).all()) for t in last["state_dict"].values())


def test_checkpoints_of_older_t4m_still_resume(tiny_world: Path, tmp_path: Path, uninterrupted: Path) -> None:
    """Older t4m-train checkpoints held omegaconf containers and (Hydra 1.3's) partial optimisers in their
    hyper-parameters."""
    old = torch.load(uninterrupted / "checkpoints" / "last.ckpt", weights_only=True)
    old["hyper_parameters"] = {
        "optimizer": functools.partial(torch.optim.AdamW, lr=1e-3, betas=OmegaConf.create([0.9, 0.999])),
        "exclude_labels": OmegaConf.create([5]),
        "projector": OmegaConf.create({"map_size": [100, 100]}),
        "num_classes": 13,
    }
    legacy = tmp_path / "legacy.ckpt"
    torch.save(old, legacy)
    with pytest.raises(pickle.UnpicklingError):
        torch.load(legacy, weights_only=True)
    assert read_lightning_checkpoint(legacy)["hyper_parameters"] == {"num_classes": 13}
    out = tmp_path / "continued"
    run(short_run(tiny_world, out, "trainer.max_epochs=4", f"ckpt_path={legacy}"))
    assert read_lightning_checkpoint(out / "checkpoints" / "last.ckpt")["global_step"] == 8
