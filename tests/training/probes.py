"""Callbacks the training tests inject through Hydra: a signal sent to the run, weights turned to NaN."""

from __future__ import annotations

import os
import signal

import lightning as L
import torch


class SendSignal(L.Callback):
    """Sends ``signum`` to this process when training batch ``batch`` of epoch ``epoch`` starts."""

    def __init__(self, epoch: int, batch: int, signum: str = "SIGTERM") -> None:
        self.epoch, self.batch, self.signum = epoch, batch, getattr(signal, signum)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if (trainer.current_epoch, batch_idx) == (self.epoch, self.batch):
            os.kill(os.getpid(), self.signum)


class PoisonWeights(L.Callback):
    """Fills the first parameter with NaN when training batch ``batch`` of epoch ``epoch`` starts."""

    def __init__(self, epoch: int, batch: int) -> None:
        self.epoch, self.batch = epoch, batch

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if (trainer.current_epoch, batch_idx) == (self.epoch, self.batch):
            with torch.no_grad():
                next(pl_module.parameters()).fill_(float("nan"))


class CorruptFile(L.Callback):
    """Cuts ``path`` to half its size when training starts (after the data were checked), as a copy or a
    write interrupted on a full disk would leave it."""

    def __init__(self, path: str) -> None:
        self.path = path

    def on_train_start(self, trainer, pl_module) -> None:
        os.truncate(self.path, os.path.getsize(self.path) // 2)
