"""Preemption callback, resume state, checkpoint IO and ckpt_path resolution, on a tiny stand-in module."""

from __future__ import annotations

import functools
import os
import random
import signal
import stat
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from lightning.pytorch.utilities.exceptions import SIGTERMException
from omegaconf import OmegaConf
from torch.utils.data import TensorDataset

from t4m.data.loading import CropLoader, EpochSampler
from t4m.training.checkpoints import SafeCheckpointIO, find_checkpoint, plain_values
from t4m.training.preemption import Preemption, ResumeState, collect_rng_states, set_rng_states


class Tiny(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(3, 1)

    def training_step(self, batch, batch_idx):
        (x,) = batch
        return torch.nn.functional.dropout(self.layer(x), 0.5).pow(2).mean()

    def train_dataloader(self):
        data = TensorDataset(torch.arange(24.0).reshape(8, 3))
        return CropLoader(
            data,
            batch_size=2,
            sampler=EpochSampler(data),
            collate_fn=lambda b: (torch.utils.data.default_collate(b), []),
        )

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


class SignalAt(L.Callback):
    def __init__(self, signum: int, step: int) -> None:
        self.signum, self.step = signum, step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            os.kill(os.getpid(), self.signum)


def tiny_trainer(tmp_path: Path, *callbacks: L.Callback, epochs: int = 2) -> L.Trainer:
    return L.Trainer(
        default_root_dir=tmp_path,
        max_epochs=epochs,
        callbacks=[ResumeState(), *callbacks],
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        plugins=[SafeCheckpointIO()],
    )


@pytest.mark.parametrize("signum", [signal.SIGUSR1, signal.SIGUSR2, signal.SIGTERM])
def test_stop_signal_writes_a_checkpoint_between_steps_and_stops(tmp_path: Path, signum: int) -> None:
    before = signal.getsignal(signum)
    preemption = Preemption(tmp_path / "checkpoints", requeue=False)
    trainer = tiny_trainer(tmp_path, preemption, SignalAt(signum, step=5))
    with pytest.raises(SIGTERMException):
        trainer.fit(Tiny())
    saved = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=True)
    assert saved["global_step"] == 6 and saved["epoch"] == 1  # the step that was running when it came
    assert saved["callbacks"]["ResumeState"]["train_loader"] == {"epoch": 1, "batches": 2}
    assert signal.getsignal(signum) == before  # the handlers are put back


def test_resume_from_preemption_equals_uninterrupted_run(tmp_path: Path) -> None:
    L.seed_everything(3)
    reference = Tiny()
    tiny_trainer(tmp_path / "a", epochs=3).fit(reference)
    L.seed_everything(3)
    with pytest.raises(SIGTERMException):
        tiny_trainer(
            tmp_path / "b", Preemption(tmp_path / "b", requeue=False), SignalAt(signal.SIGTERM, 6)
        ).fit(Tiny())
    L.seed_everything(3)
    resumed = Tiny()
    tiny_trainer(tmp_path / "c", epochs=3).fit(resumed, ckpt_path=tmp_path / "b" / "last.ckpt")
    assert torch.equal(resumed.layer.weight, reference.layer.weight)  # dropout and batch order both restored


def test_requeue_under_slurm_calls_scontrol(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "scontrol.log"
    fake = tmp_path / "bin" / "scontrol"
    fake.parent.mkdir()
    fake.write_text(f'#!/bin/sh\necho "$@" >> {log}\n')
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("SLURM_ARRAY_JOB_ID", "4242")
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "3")
    trainer = tiny_trainer(tmp_path, Preemption(tmp_path, requeue=True), SignalAt(signal.SIGUSR2, step=1))
    with pytest.raises(SIGTERMException):
        trainer.fit(Tiny())
    assert log.read_text().split() == ["requeue", "4242_3"]
    assert (tmp_path / "last.ckpt").is_file()


def test_rng_states_survive_a_weights_only_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(1), np.random.seed(2), random.seed(3)
    torch.save(collect_rng_states(), tmp_path / "rng.pt")
    expected = (torch.rand(3), np.random.rand(3), random.random())
    set_rng_states(torch.load(tmp_path / "rng.pt", weights_only=True))
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert (
        torch.equal(expected[0], again[0])
        and np.array_equal(expected[1], again[1])
        and expected[2] == again[2]
    )


def test_checkpoint_io_refuses_objects_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    io = SafeCheckpointIO()
    io.save_checkpoint(
        {"state_dict": {"w": torch.zeros(2)}, "hyper_parameters": {"lr": 1e-3}}, tmp_path / "ok.ckpt"
    )
    assert torch.load(tmp_path / "ok.ckpt", weights_only=True)["hyper_parameters"] == {"lr": 1e-3}
    with pytest.raises(TypeError, match=r"hyper_parameters/optimizer \(functools.partial\)"):
        io.save_checkpoint(
            {"hyper_parameters": {"optimizer": functools.partial(torch.optim.SGD, lr=1)}}, tmp_path / "x.ckpt"
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.ckpt"]


def test_plain_values_turns_omegaconf_into_lists_and_refuses_factories() -> None:
    assert plain_values({"exclude_labels": OmegaConf.create([5]), "pair": (1, 2)}) == {
        "exclude_labels": [5],
        "pair": [1, 2],
    }
    with pytest.raises(TypeError, match="optimizer"):
        plain_values({"optimizer": functools.partial(torch.optim.SGD, lr=1)})


def _run_folder(path: Path, age: float = 0.0) -> Path:
    last = path / "checkpoints" / "last.ckpt"
    last.parent.mkdir(parents=True)
    last.write_bytes(b"")
    os.utime(last, (1e9 + age, 1e9 + age))
    return last


def test_ckpt_path_last_prefers_the_run_folder_then_the_newest_sibling(tmp_path: Path) -> None:
    older, newer = _run_folder(tmp_path / "runs" / "a"), _run_folder(tmp_path / "runs" / "b", age=10)
    fresh = tmp_path / "runs" / "c"
    assert find_checkpoint("last", fresh) == newer
    assert find_checkpoint("last", fresh, search_siblings=False) is None  # a sweep job starts afresh
    assert find_checkpoint("last", tmp_path / "runs" / "a") == older
    assert find_checkpoint(tmp_path / "runs" / "a", fresh) == older  # a run folder
    assert find_checkpoint(None, fresh) is None
    with pytest.raises(FileNotFoundError, match=r"no checkpoints/last\.ckpt"):
        find_checkpoint("last", tmp_path / "elsewhere" / "run")
    with pytest.raises(FileNotFoundError, match=r"nope\.ckpt"):
        find_checkpoint(tmp_path / "nope.ckpt", fresh)
