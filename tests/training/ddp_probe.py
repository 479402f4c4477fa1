"""A callback used by the DDP test: records what each process saw and what the metric reported."""

from __future__ import annotations

import json
import os
from pathlib import Path

import lightning as L


class ReductionProbe(L.Callback):
    """Writes ``rank{r}.json`` with the observed cells this rank evaluated and the reduced metric counts."""

    def __init__(self, dirpath: str) -> None:
        self.dirpath = Path(dirpath)
        self.local_cells = 0

    def on_validation_batch_end(
        self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0
    ) -> None:
        self.local_cells += int(batch["observed"].sum())

    def on_validation_end(self, trainer, pl_module) -> None:
        confusion = pl_module.last_results["val"]["confusion"]
        logged = float(trainer.callback_metrics["val/acc"])
        self.dirpath.mkdir(parents=True, exist_ok=True)
        record = {
            "world_size": trainer.world_size,
            "local_cells": self.local_cells,
            "reduced_cells": int(confusion.sum()),
            "reduced_acc": float(confusion.diag().sum() / confusion.sum()),
            "logged_acc": logged,
            "pid": os.getpid(),
        }
        (self.dirpath / f"rank{trainer.global_rank}.json").write_text(json.dumps(record))
