"""Training resources of a run, for the paper's Table 3 (two-stage vs one-stage): a Lightning callback.

:class:`ResourceMonitor` records, per run:

- ``storage_bytes``: what the pipeline stores beside the dataset (the two-stage pipeline's features, from the
  task's ``resource_report()``; 0 for one-stage pipelines), with the offline stage's time and bytes written;
- ``train_seconds_per_epoch``: wall time of a training epoch, validation excluded (mean over epochs);
- ``load_seconds_per_epoch``: time the training loop waits for its next batch (from the end of one step to
  the start of the next, so loading, collation and the move to the device; mean over epochs);
- ``peak_rss_bytes``: the largest resident memory of the process and its DataLoader workers, sampled during
  training (shared pages count once per process), and never below the process's own peak;
- ``peak_accelerator_bytes``: the largest CUDA memory allocated by tensors, when training runs on a GPU;
- ``params`` / ``trainable_params``: parameter counts of the task (frozen ones included in ``params``);
- ``train_crops_per_epoch``, ``frames_per_crop``, ``image_pixels``: the size of an epoch, which
  ``t4m-tables`` needs to extrapolate Table 3 to the full Matterport3D training set.

:meth:`ResourceMonitor.summary` returns them under ``resources/``; ``t4m-train`` writes them to
``metrics.json``.
"""

from __future__ import annotations

import resource
import sys
import time
from typing import Any

import lightning as L
import psutil
import torch

__all__ = ["RESOURCE_PREFIX", "ResourceMonitor", "process_rss"]

RESOURCE_PREFIX = "resources/"


def process_rss() -> int:
    """Resident bytes of this process plus its child processes (DataLoader workers) now."""
    me = psutil.Process()
    total = me.memory_info().rss
    for child in me.children(recursive=True):
        try:
            total += child.memory_info().rss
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
        self.report: dict[str, float] = {}
        self.params = 0
        self.trainable_params = 0
        self._epoch_start = self._ready = self._val_start = 0.0
        self._val_seconds = self._load = 0.0
        self._epoch_crops = 0

    def _sample_rss(self) -> None:
        self.peak_rss = max(self.peak_rss, process_rss(), _own_peak_rss())

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if pl_module.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(pl_module.device)
        self._sample_rss()

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._epoch_start = self._ready = time.perf_counter()
        self._val_seconds = self._load = 0.0
        self._epoch_crops = 0

    def on_train_batch_start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        self._load += time.perf_counter() - self._ready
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
        report = getattr(pl_module, "resource_report", None)
        self.report = dict(report()) if callable(report) else {}
        self.params = sum(p.numel() for p in pl_module.parameters())
        self.trainable_params = sum(p.numel() for p in pl_module.parameters() if p.requires_grad)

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
        }
        if self.peak_accelerator is not None:
            values["peak_accelerator_bytes"] = float(self.peak_accelerator)
        return {RESOURCE_PREFIX + key: value for key, value in values.items()}
