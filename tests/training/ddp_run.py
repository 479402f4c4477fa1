"""A two-process CPU DDP fit (Lightning's ``ddp``, gloo) of a tiny mapper on a crop folder, for test_ddp_fit.

``python -m tests.training.ddp_run ROOT OUT BAD [CKPT]``: trains one epoch (two with ``CKPT``, resuming from
it) with batches of one crop, the crops named in ``BAD`` (comma-separated, of any split) unreadable during
the epoch (``data.skip_bad``), and t4m-train's callbacks; process 1 is started by process 0 (Lightning's
launcher re-runs this module), as t4m-train's are. Each process writes ``OUT/rank{r}.pt`` with what it saw
(:class:`Record`).
"""

from __future__ import annotations

import resource
import sys
from functools import partial
from pathlib import Path
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from lightning.pytorch.callbacks import ModelCheckpoint
from torch import nn

from t4m.data.datamodule import CropsDataModule
from t4m.data.loading import EmptyBatch
from t4m.data.smnet import DatasetFormatError, SMNetCrops
from t4m.metrics import MapMetrics
from t4m.models.trans4map import Trans4MapOutput
from t4m.training.callbacks import SkippedCrops, StopOnNonFiniteLoss
from t4m.training.preemption import Preemption, ResumeState
from t4m.training.resources import ResourceMonitor
from t4m.training.tasks import MapTask

MAP_SIZE = (100, 100)


class TinyNet(nn.Module):
    """The frames' mean colour pooled to the map, then a 1x1 convolution: (B, 13, Hm, Wm) logits."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 13, 1)

    def forward(self, rgb, depth, pose, intrinsics, world_shift, indices=None) -> Trans4MapOutput:
        frames = rgb.float().mean(1)  # (B, 3, H, W)
        logits = self.conv(F.adaptive_avg_pool2d(frames, MAP_SIZE))
        return Trans4MapOutput(logits, torch.ones_like(logits[:, 0], dtype=torch.bool))


class FailingCrops(SMNetCrops):
    """SMNet crops of which those named in ``bad`` fail to read, as files corrupted during the epoch."""

    def __init__(self, *args: Any, bad: set[str], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.bad = bad

    def read(self, i: int, rgb: bool = True) -> dict:
        if self.names[i] in self.bad:
            raise DatasetFormatError(f"Cannot read {self.crop_path(self.names[i])}: truncated")
        return super().read(i, rgb)


class BadCropData(CropsDataModule):
    """A crop folder whose crops named in ``bad`` are unreadable."""

    def __init__(self, root: str, bad: set[str]) -> None:
        super().__init__(root, frames=1, batch_size=1, map_size=MAP_SIZE, skip_bad=True)
        self.bad = bad

    def make_dataset(self, split: str, names: list[str]) -> SMNetCrops:
        return FailingCrops(self.root, names, frames=self.frames, bad=self.bad)


class Record(L.Callback):
    """Writes what this process saw: empty batches, steps, weights, resources, val confusion and loss (and
    those process 0 computes alone over every readable val crop), random states when training starts."""

    def __init__(self, out: Path, monitor: ResourceMonitor) -> None:
        self.out, self.monitor = out, monitor
        self.record: dict[str, Any] = {"empty_batches": 0}

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.record["rng_at_start"] = torch.get_rng_state()  # after ResumeState restored a checkpoint's

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self.record["empty_batches"] += isinstance(batch, EmptyBatch)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        torch.rand(trainer.global_rank + 1)  # the processes draw differently (as augmentation may)

    def on_fit_end(self, trainer: L.Trainer, pl_module: MapTask) -> None:
        self.record.update(
            rank=trainer.global_rank,
            global_step=trainer.global_step,
            weights=[p.detach().clone() for p in pl_module.parameters()],
            resources=self.monitor.summary(),
            own_peak_rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            skipped=float(trainer.callback_metrics["data/skipped_crops"]),
            val_confusion=pl_module.last_results["val"]["confusion"],
            val_loss=float(trainer.callback_metrics["val/loss"]),
        )
        if trainer.global_rank == 0:
            confusion, loss = _val_alone(pl_module, trainer.datamodule)
            self.record.update(single_process_confusion=confusion, single_process_val_loss=loss)
        torch.save(self.record, self.out / f"rank{trainer.global_rank}.pt")


def _val_alone(task: MapTask, data: CropsDataModule) -> tuple[torch.Tensor, float]:
    """(val confusion matrix, mean val loss per crop) of ``task`` over every readable val crop, in this
    process only."""
    metrics = MapMetrics(sync_on_compute=False)
    dataset = data.dataset("val")
    losses = []
    with torch.no_grad():
        for i in range(len(dataset)):
            try:
                sample = dataset[i]
            except DatasetFormatError:
                continue
            batch = {k: v.unsqueeze(0) if isinstance(v, torch.Tensor) else v for k, v in sample.items()}
            loss, out = task._loss(batch)
            metrics.update(out.logits.argmax(1), batch["semmap"], batch["observed"])
            losses.append(float(loss))
    return metrics.compute()["confusion"], sum(losses) / len(losses)


def main(root: str, out: str, bad: str, ckpt: str | None = None) -> None:
    L.seed_everything(0, workers=True)
    out_dir = Path(out)
    monitor = ResourceMonitor(rss_every_n_steps=1)
    callbacks = [
        monitor,
        ResumeState(),
        StopOnNonFiniteLoss(),
        SkippedCrops(),
        ModelCheckpoint(dirpath=out_dir / "checkpoints", filename="last", save_top_k=1),
        Record(out_dir, monitor),
        Preemption(out_dir / "checkpoints"),
    ]
    trainer = L.Trainer(
        accelerator="cpu",
        devices=2,
        strategy="ddp",
        max_epochs=2 if ckpt else 1,
        num_sanity_val_steps=0,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=callbacks,
        default_root_dir=out,
    )
    task = MapTask(TinyNet(), partial(torch.optim.SGD, lr=0.1))
    trainer.fit(task, datamodule=BadCropData(root, set(bad.split(","))), ckpt_path=ckpt)


if __name__ == "__main__":
    main(*sys.argv[1:])
