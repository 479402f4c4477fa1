"""Surviving preemption: a checkpoint (plus a SLURM requeue) on SIGTERM / SIGUSR, and exact resumes.

A resumed run continues exactly where the interrupted one stopped: Lightning restores the weights,
optimiser, scheduler, epoch and step; :class:`ResumeState` the random number generators and the
position of :class:`t4m.data.loading.CropLoader` in the epoch.
"""

from __future__ import annotations

import logging
import os
import random
import re
import signal
import subprocess
import threading
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.fabric.plugins.environments import SLURMEnvironment
from lightning.pytorch.utilities.exceptions import SIGTERMException

from t4m.ranks import gather_from_ranks
from t4m.training.checkpoints import LAST_CHECKPOINT

__all__ = [
    "STOP_SIGNALS",
    "Preemption",
    "ResumeState",
    "collect_rng_states",
    "requeue_slurm_job",
    "set_rng_states",
]

log = logging.getLogger(__name__)

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)
"""What a scheduler sends before it stops a job: SIGTERM (preemption, ``scancel``, the time limit),
SIGUSR1 (``sbatch --signal``, Lightning's requeue signal) and SIGUSR2 (submitit's ``--signal=USR2@...``)."""


def collect_rng_states() -> dict[str, Any]:
    """The torch (CPU and every CUDA device), NumPy and Python random states, as plain values.

    (Lightning's own collector keeps NumPy's state as an array, which ``weights_only`` reads refuse.)
    """
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    states: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": str(kind),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": random.getstate(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    """Restore what :func:`collect_rng_states` returned."""
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state((n["kind"], keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in states and torch.cuda.is_available():
        if len(states["cuda"]) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(states["cuda"])
        else:
            log.warning(
                "checkpoint holds %d CUDA RNG states for %d devices: not restored",
                len(states["cuda"]),
                torch.cuda.device_count(),
            )


class ResumeState(L.Callback):
    """Save the random states and the training loader's position in every checkpoint; restore both when
    training resumes from one.

    They are restored when training starts (after Lightning's sanity check), so a resumed run draws the
    same numbers (drop-path, augmentation) and the same batches as the uninterrupted run from the
    checkpoint's step on. The checkpoint holds every process's random states (``rng_ranks``, in rank order;
    gathered when it is written, which Lightning does on every process) and each process restores its own
    (its CUDA generators included), and the position of its own loader shard (they advance together). A
    checkpoint from another number of processes, or from a t4m version that kept only process 0's states
    (``rng``), gives every process process 0's states, with a warning for the former.

    (Lightning restores a loader with ``state_dict`` / ``load_state_dict`` itself, unless the loader was
    built before the checkpoint was read, as it is when a per-step scheduler asks for
    ``estimated_stepping_batches``; this callback restores it in both cases.)
    """

    def __init__(self) -> None:
        self.pending: dict[str, Any] | None = None
        self.trainer: L.Trainer | None = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self.trainer = trainer

    def _train_loader(self) -> Any:
        loader = self.trainer.train_dataloader if self.trainer is not None else None
        return loader if callable(getattr(loader, "load_state_dict", None)) else None

    def state_dict(self) -> dict[str, Any]:
        ranks = gather_from_ranks(collect_rng_states())  # a collective: every process writes checkpoints
        state: dict[str, Any] = {"rng": ranks[0], "rng_ranks": ranks}
        loader = self._train_loader()
        if loader is not None:
            state["train_loader"] = loader.state_dict()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.pending = state_dict

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.pending is None:
            return
        ranks = self.pending.get("rng_ranks")
        if ranks is not None and len(ranks) == trainer.world_size:
            set_rng_states(ranks[trainer.global_rank])
        else:
            if ranks is not None:
                log.warning(
                    "checkpoint holds the random states of %d processes, resumed on %d: every process "
                    "restores those of process 0",
                    len(ranks),
                    trainer.world_size,
                )
            set_rng_states(self.pending["rng"])
        loader = self._train_loader()
        if loader is not None and "train_loader" in self.pending:
            loader.load_state_dict(self.pending["train_loader"])
        self.pending = None


def _slurm_job_id() -> str:
    array_job = os.environ.get("SLURM_ARRAY_JOB_ID")
    if array_job is not None:
        return f"{array_job}_{os.environ['SLURM_ARRAY_TASK_ID']}"
    return os.environ["SLURM_JOB_ID"]


def requeue_slurm_job() -> bool:
    """``scontrol requeue`` this SLURM job (array task); returns whether scontrol succeeded."""
    job = _slurm_job_id()
    if not re.fullmatch(r"[0-9_]+", job):
        raise ValueError(f"SLURM job id {job!r} is not a job id")
    try:
        result = subprocess.run(["scontrol", "requeue", job], capture_output=True, text=True, check=False)
    except FileNotFoundError:
        log.error("cannot requeue SLURM job %s: scontrol is not on PATH", job)
        return False
    if result.returncode != 0:
        log.error("scontrol requeue %s failed (%d): %s", job, result.returncode, result.stderr.strip())
        return False
    log.warning("requeued SLURM job %s", job)
    return True


class Preemption(L.Callback):
    """On SIGTERM, SIGUSR1 or SIGUSR2: write ``last.ckpt`` at the end of the current training batch (or
    of the epoch, for a signal during validation), requeue the job under SLURM, and stop with Lightning's
    ``SIGTERMException``.

    The signal only sets a flag; the checkpoint is written between steps, after every process agreed to
    stop, so it is consistent (Lightning's own SLURM handler saves from inside the signal handler, in the
    middle of a step, which is why t4m-train turns its auto-requeue off and requeues here). A validation is
    not cut short (its metrics would be incomplete): the run stops when it and the epoch's checkpoints end.

    Args:
        dirpath: the folder of ``last.ckpt`` (a run's ``checkpoints/``, where ``ckpt_path=last`` looks).
        requeue: requeue with ``scontrol requeue``; default: when running under SLURM.
    """

    def __init__(self, dirpath: str | Path, requeue: bool | None = None) -> None:
        self.dirpath = Path(dirpath)
        self.requeue = requeue
        self.received: int | None = None
        self.saved: Path | None = None
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.received is None:
            log.warning(
                "received %s: writing a checkpoint at the end of this step", signal.Signals(signum).name
            )
        self.received = signum

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # Installed after Lightning's handlers (which would stop in the middle of a validation).
        if threading.current_thread() is not threading.main_thread():
            return
        if trainer.received_sigterm:
            self.received = signal.SIGTERM
        for signum in STOP_SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handler)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._restore()

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self._restore()

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        self._previous = {}

    def _should_stop(self, trainer: L.Trainer) -> bool:
        asked = self.received is not None
        return trainer.strategy.reduce_boolean_decision(asked, all=False) if trainer.world_size > 1 else asked

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, *args: Any) -> None:
        if self._should_stop(trainer):
            self.stop(trainer)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        # A signal that came during the epoch's validation, whose checkpoints are written by now; after the
        # last epoch the run ends anyway (and reports its metrics).
        last_epoch = trainer.max_epochs not in (None, -1) and trainer.current_epoch + 1 >= trainer.max_epochs
        if not last_epoch and self._should_stop(trainer):
            self.stop(trainer)

    def stop(self, trainer: L.Trainer) -> None:
        """Write ``last.ckpt``, requeue under SLURM, raise ``SIGTERMException``."""
        self.saved = self.dirpath / LAST_CHECKPOINT
        trainer.save_checkpoint(self.saved)
        requeue = self.requeue if self.requeue is not None else SLURMEnvironment.detect()
        if requeue and trainer.is_global_zero:
            requeue_slurm_job()
        name = signal.Signals(self.received).name if self.received is not None else "a stop signal"
        log.warning(
            "%s: checkpoint %s written at global step %d; stopping", name, self.saved, trainer.global_step
        )
        raise SIGTERMException
