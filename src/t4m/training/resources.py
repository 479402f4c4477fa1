"""Training resources of a run, for the paper's Table 3 (two-stage vs one-stage): a Lightning callback.

:class:`ResourceMonitor` records, per run (under DDP, over all ``world_size`` processes, as stated):

- ``storage_bytes``: what the pipeline stores beside the dataset (the two-stage pipeline's features, from the
  task's ``resource_report()``; 0 for one-stage pipelines), with the offline stage's time and bytes written;
- ``train_seconds_per_epoch``: wall time of a training epoch, validation excluded (mean over epochs; under
  DDP the slowest process's, as the processes wait for each other at every step);
- ``load_seconds_per_epoch``: time the training loop waits for its next batch (from the end of one step to
  the start of the next, so loading, collation and the move to the device; mean over epochs; under DDP the
  largest of the processes');
- ``peak_rss_bytes``: host memory, the largest resident memory of one training process with its DataLoader
  workers, sampled during training (shared pages count once per process), and never below the process's
  own peak; under DDP the largest over the processes (each counted without the other processes, which
  Lightning's launcher starts as children of process 0), so the job holds up to ``world_size`` times it;
- ``peak_accelerator_bytes``: the largest CUDA memory allocated by tensors on one GPU (the largest over the
  processes), when training runs on GPUs; absent on the CPU;
- ``params`` / ``trainable_params``: parameter counts of the task (frozen ones included in ``params``);
- ``train_crops_per_epoch``, ``frames_per_crop``, ``image_pixels``: the size of an epoch (crops summed over
  the processes, unreadable crops skipped with ``data.skip_bad`` left out), which ``t4m-tables`` needs to
  extrapolate Table 3 to the full Matterport3D training set: per-epoch seconds x full-set crops / crops
  per epoch is then the wall time on ``world_size`` processes;
- ``world_size``: the training processes (GPUs) the figures come from.

:meth:`ResourceMonitor.summary` returns them under ``resources/``; ``t4m-train`` writes them to
``metrics.json``.
"""

from __future__ import annotations

import os
import resource
import socket
import sys
import time
from typing import Any

import lightning as L
import psutil
import torch

from t4m.data.loading import EmptyBatch
from t4m.ranks import gather_from_ranks

__all__ = ["RESOURCE_PREFIX", "ResourceMonitor", "process_rss"]

RESOURCE_PREFIX = "resources/"


def process_rss(exclude: frozenset[int] = frozenset()) -> int:
    """Resident bytes of this process plus its descendants (DataLoader workers) now, leaving out the
    processes ``exclude`` names (pids) and theirs."""
    total, pending = 0, [psutil.Process()]
    while pending:
        process = pending.pop()
        try:
            total += process.memory_info().rss
            pending.extend(c for c in process.children() if c.pid not in exclude)
        except psutil.Error:  # a worker that just exited
            continue
    return total


def _own_peak_rss() -> int:
    """This process's peak resident bytes so far (``getrusage``: KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


class ResourceMonitor(L.Callback):
    """Time, memory and storage of a run's training (see the module docstring).

    Args:
        rss_every_n_steps: sample the resident memory every this many training steps (and at every epoch
            end); sampling walks the process tree, so not every step.
    """

    def __init__(self, rss_every_n_steps: int = 10) -> None:
        self.rss_every_n_steps = max(1, int(rss_every_n_steps))
        self.epoch_seconds: list[float] = []
        self.load_seconds: list[float] = []
        self.crops: list[int] = []
        self.frames_per_crop = 0
        self.image_pixels = 0
        self.peak_rss = 0
        self.peak_accelerator: int | None = None
        self.world_size = 1
        self.report: dict[str, float] = {}
        self.params = 0
        self.trainable_params = 0
        self._epoch_start = self._ready = self._val_start = 0.0
        self._val_seconds = self._load = 0.0
        self._epoch_crops = 0
        self._other_ranks: frozenset[int] = frozenset()

    def _sample_rss(self) -> None:
        self.peak_rss = max(self.peak_rss, process_rss(self._other_ranks), _own_peak_rss())

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(pl_module.device)
        host, pid = socket.gethostname(), os.getpid()
        ranks = gather_from_ranks((host, pid))
        self._other_ranks = frozenset(p for h, p in ranks if h == host and p != pid)
        self._sample_rss()

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._epoch_start = self._ready = time.perf_counter()
        self._val_seconds = self._load = 0.0
        self._epoch_crops = 0

    def on_train_batch_start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        self._load += time.perf_counter() - self._ready
        if isinstance(batch, EmptyBatch):  # its crops were unreadable: none trained on
            return
        depth = batch["depth"]  # every pipeline's batches have depth (B, T, H, W)
        self._epoch_crops += int(depth.shape[0])
        self.frames_per_crop = int(depth.shape[1])
        self.image_pixels = int(depth.shape[2] * depth.shape[3])

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if batch_idx % self.rss_every_n_steps == 0:
            self._sample_rss()
        self._ready = time.perf_counter()

    def on_validation_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._val_start = time.perf_counter()

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # validation inside an epoch is not training time (the sanity check precedes the epoch's start)
        self._val_seconds += time.perf_counter() - self._val_start

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.epoch_seconds.append(time.perf_counter() - self._epoch_start - self._val_seconds)
        self.load_seconds.append(self._load)
        self.crops.append(self._epoch_crops)
        self._sample_rss()

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._sample_rss()
        if pl_module.device.type == "cuda":
            self.peak_accelerator = int(torch.cuda.max_memory_allocated(pl_module.device))
        self._reduce_over_ranks()
        report = getattr(pl_module, "resource_report", None)
        self.report = dict(report()) if callable(report) else {}
        self.params = sum(p.numel() for p in pl_module.parameters())
        self.trainable_params = sum(p.numel() for p in pl_module.parameters() if p.requires_grad)

    def _reduce_over_ranks(self) -> None:
        """Every process's figures combined (the same on every process): epoch and load times the largest
        per epoch, crops summed per epoch, peak memories the largest (a collective)."""
        ranks = gather_from_ranks(
            (self.epoch_seconds, self.load_seconds, self.crops, self.peak_rss, self.peak_accelerator)
        )
        self.world_size = len(ranks)
        epochs, loads, crops, rss, accelerator = zip(*ranks, strict=True)
        self.epoch_seconds = [max(e) for e in zip(*epochs, strict=True)]
        self.load_seconds = [max(e) for e in zip(*loads, strict=True)]
        self.crops = [sum(e) for e in zip(*crops, strict=True)]
        self.peak_rss = max(rss)
        on_gpu = [a for a in accelerator if a is not None]
        self.peak_accelerator = max(on_gpu) if on_gpu else None

    def summary(self) -> dict[str, float]:
        """``{"resources/<key>": value}`` of a finished fit (empty before any training epoch)."""
        if not self.epoch_seconds:
            return {}
        epochs = len(self.epoch_seconds)
        values: dict[str, float] = {
            "storage_bytes": 0.0,
            **self.report,
            "epochs": float(epochs),
            "train_seconds_per_epoch": sum(self.epoch_seconds) / epochs,
            "load_seconds_per_epoch": sum(self.load_seconds) / epochs,
            "train_crops_per_epoch": sum(self.crops) / epochs,
            "frames_per_crop": float(self.frames_per_crop),
            "image_pixels": float(self.image_pixels),
            "peak_rss_bytes": float(self.peak_rss),
            "params": float(self.params),
            "trainable_params": float(self.trainable_params),
            "world_size": float(self.world_size),
        }
        if self.peak_accelerator is not None:
            values["peak_accelerator_bytes"] = float(self.peak_accelerator)
        return {RESOURCE_PREFIX + key: value for key, value in values.items()}
