"""Checkpoint files of t4m-train: plain contents, atomic writes, safe reads, and finding the one to resume.

Every checkpoint holds only what ``torch.load(weights_only=True)`` reads (tensors, numbers, strings, None
and lists / tuples / dicts of them): :class:`SafeCheckpointIO` refuses to write anything else, naming the
entry, so a checkpoint that was written can always be resumed from. Task hyper-parameters go through
:func:`plain_values` (omegaconf containers become lists and dicts; factories such as partial optimisers
are not hyper-parameters: the run config in ``t4m_config`` records them).
"""

from __future__ import annotations

import collections
import logging
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO
from omegaconf import DictConfig, ListConfig, OmegaConf

from t4m.compat.formats import read_lightning_checkpoint

__all__ = [
    "CHECKPOINT_DIR",
    "LAST_CHECKPOINT",
    "SafeCheckpointIO",
    "find_checkpoint",
    "plain_values",
    "unplain_entries",
]

log = logging.getLogger(__name__)

CHECKPOINT_DIR = "checkpoints"
"""Folder of a run holding its checkpoints (``conf/callbacks/default.yaml``)."""
LAST_CHECKPOINT = "last.ckpt"
"""The checkpoint Lightning's ``save_last`` and a preemption write, and ``ckpt_path=last`` resumes."""

_LEAVES = (torch.Tensor, int, float, str, bytes, bool, type(None), torch.dtype, torch.device)
_CONTAINERS = (dict, collections.OrderedDict, list, tuple, set)
"""Exactly these types (subclasses such as Lightning's AttributeDict are pickled by name and refused)."""


def plain_values(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` with omegaconf containers and tuples turned into plain lists and dicts.

    For ``save_hyperparameters``: the result loads with ``torch.load(weights_only=True)``.

    Raises:
        TypeError: a value is not plain data (a module, a partial optimiser, ...); the message names it.
    """
    plain = {
        key: OmegaConf.to_container(value, resolve=True)
        if isinstance(value, DictConfig | ListConfig)
        else value
        for key, value in values.items()
    }
    plain = {key: list(value) if isinstance(value, tuple) else value for key, value in plain.items()}
    bad = list(unplain_entries(plain))
    if bad:
        raise TypeError(
            f"hyper-parameters must be plain values (numbers, strings, lists, dicts), got {', '.join(bad)}; "
            "leave objects out of save_hyperparameters (the run config stored with the checkpoint names "
            "them)."
        )
    return plain


def unplain_entries(obj: Any, path: str = "") -> Iterator[str]:
    """``"a/b (type)"`` for each entry of ``obj`` that ``torch.load(weights_only=True)`` would refuse."""
    if isinstance(obj, _LEAVES):
        return
    if type(obj) in _CONTAINERS:
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        for key, value in items:
            yield from unplain_entries(value, f"{path}/{key}")
        return
    yield f"{path or '/'} ({type(obj).__module__}.{type(obj).__qualname__})"


class SafeCheckpointIO(TorchCheckpointIO):
    """Lightning's torch checkpoint IO, made safe for preemption and for ``weights_only`` reads.

    - Writes go to a temporary file that replaces the target once complete: a job killed while writing
      leaves the previous checkpoint intact.
    - A checkpoint with an entry ``torch.load(weights_only=True)`` would refuse is not written (the error
      names the entry), so every checkpoint can be resumed from.
    - Reads use :func:`t4m.compat.read_lightning_checkpoint` (``weights_only=True``; checkpoints written
      by older t4m versions, with omegaconf or Hydra objects in their hyper-parameters, load too).
    """

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any | None = None
    ) -> None:
        bad = list(unplain_entries(checkpoint))
        if bad:
            raise TypeError(
                f"checkpoint {path} would hold objects that torch.load(weights_only=True) cannot read: "
                f"{', '.join(bad[:5])}. Store plain values (tensors, numbers, strings, lists, dicts) in "
                "checkpoints and hyper-parameters."
            )
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            super().save_checkpoint(checkpoint, tmp, storage_options)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def load_checkpoint(
        self, path: str | os.PathLike, map_location: Any | None = None, weights_only: bool | None = None
    ) -> dict[str, Any]:
        if not Path(path).is_file():
            raise FileNotFoundError(f"Checkpoint not found: {path}. Pass ckpt_path=PATH to a .ckpt file.")
        return read_lightning_checkpoint(path)


def _last_in(folder: Path) -> Path | None:
    for candidate in (folder / CHECKPOINT_DIR / LAST_CHECKPOINT, folder / LAST_CHECKPOINT):
        if candidate.is_file():
            return candidate
    return None


def find_checkpoint(ckpt_path: str | Path | None, run_dir: Path, search_siblings: bool = True) -> Path | None:
    """The checkpoint ``t4m-train ckpt_path=...`` resumes from.

    Args:
        ckpt_path: a ``.ckpt`` file; a run folder (its ``checkpoints/last.ckpt``); ``"last"``: this run
            folder's ``checkpoints/last.ckpt`` (a requeued job, or ``hydra.run.dir`` / ``hydra.sweep.dir``
            pointed at an earlier run), else, with ``search_siblings``, the newest ``last.ckpt`` of the
            run folders beside it (the previous runs of the same task); None: no checkpoint.
        run_dir: this run's output folder.
        search_siblings: look beside ``run_dir`` for ``last`` (single runs; a sweep's job only resumes
            its own folder and otherwise starts afresh).

    Raises:
        FileNotFoundError: the file or folder does not exist, or ``last`` finds nothing (the message says
            where it looked).
    """
    if ckpt_path is None or str(ckpt_path) in ("", "null", "none"):
        return None
    if str(ckpt_path) != "last":
        path = Path(ckpt_path)
        if path.is_dir():
            found = _last_in(path)
            if found is None:
                raise FileNotFoundError(
                    f"ckpt_path={path} is a folder without {CHECKPOINT_DIR}/{LAST_CHECKPOINT}."
                )
            return found
        if not path.is_file():
            raise FileNotFoundError(f"Checkpoint not found: {path}. Pass ckpt_path=PATH to a .ckpt file.")
        return path
    own = _last_in(run_dir)
    if own is not None:
        return own
    if not search_siblings:
        log.warning("ckpt_path=last: %s holds no %s yet, starting from scratch", run_dir, LAST_CHECKPOINT)
        return None
    siblings = [
        found for folder in run_dir.parent.glob("*") if folder != run_dir and (found := _last_in(folder))
    ]
    if not siblings:
        raise FileNotFoundError(
            f"ckpt_path=last: no {CHECKPOINT_DIR}/{LAST_CHECKPOINT} in {run_dir} or the runs beside it in "
            f"{run_dir.parent}; pass ckpt_path=PATH to a checkpoint or to a run folder."
        )
    newest = max(siblings, key=lambda p: p.stat().st_mtime)
    log.warning("ckpt_path=last: resuming from %s, the newest run in %s", newest, run_dir.parent)
    return newest
