"""Reading weight files from disk and unwrapping the state dict inside, whatever wrapper it has.

Files are read with ``torch.load(weights_only=True)``, which cannot run code from the file; NumPy scalars
(the ``best_iou`` of published Trans4Map/SMNet checkpoints) are allowed as well. A file that stores other
Python objects (a Lightning checkpoint's optimiser factories, say) is only fully unpickled when the caller
trusts it (``trusted=True``); otherwise the error says so.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from t4m.compat.keys import common_prefix

__all__ = [
    "T4M_CONFIG_KEY",
    "WRAPPER_KEYS",
    "read_checkpoint",
    "read_state_dict",
    "read_t4m_checkpoint",
    "unwrap_state_dict",
]

log = logging.getLogger(__name__)

WRAPPER_KEYS: tuple[str, ...] = ("state_dict", "model_state", "model", "state_dict_ema", "model_ema")
"""Entries that hold the weights in checkpoint files, tried in this order: Lightning / mmseg / timm
(``state_dict``), Trans4Map / SMNet (``model_state``), timm / DeiT (``model``), timm's EMA copies."""

T4M_CONFIG_KEY = "t4m_config"
"""Entry of t4m checkpoints holding the resolved run config (``t4m.training.callbacks.CONFIG_KEY``)."""

_UNSUPPORTED_GLOBAL = re.compile(r"Unsupported global: GLOBAL (\S+)")


def _numpy_safe_globals() -> list[Any]:
    """NumPy scalars and dtypes, under their NumPy 1 and NumPy 2 pickle names."""
    scalar = np.core.multiarray.scalar if not hasattr(np, "_core") else np._core.multiarray.scalar
    dtypes = {type(np.dtype(code)) for code in "?bhilqBHILQefdgFDG"}
    return [
        np.dtype,
        *dtypes,
        (scalar, "numpy.core.multiarray.scalar"),
        (scalar, "numpy._core.multiarray.scalar"),
    ]


def read_checkpoint(path: str | Path, trusted: bool = False) -> Any:
    """Load a torch file from a local path (never the network) onto the CPU.

    Args:
        path: the file.
        trusted: allow full unpickling when the safe reader refuses the file. Full unpickling can run
            arbitrary code: only for files you made or trust (your own t4m-train checkpoints).

    Returns:
        The object stored in the file (usually a dict).

    Raises:
        FileNotFoundError: ``path`` is not a file.
        ValueError: the file is not a readable torch file (corrupt, truncated, another format), or it needs
            full unpickling and ``trusted`` is False; the message names the path.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weight file not found: {path} is not a file")
    try:
        with torch.serialization.safe_globals(_numpy_safe_globals()):
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises UnpicklingError, RuntimeError, EOFError, ... for bad files
        match = _UNSUPPORTED_GLOBAL.search(str(err))
        if match is None:
            raise ValueError(
                f"cannot read {path}: not a torch weight file, or a corrupt or truncated one ({err})"
            ) from err
        if not trusted:
            raise ValueError(
                f"{path} stores Python objects beside its weights (it needs {match.group(1)}), so it cannot "
                "be read with torch.load(weights_only=True). Full unpickling can run arbitrary code; if you "
                "trust the file, load it with trusted=True (t4m-convert --trust), or re-save just its "
                "state dict."
            ) from err
    log.info("%s needs full unpickling (trusted=True): reading it with torch.load(weights_only=False)", path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise ValueError(f"cannot read {path}: {err}") from err


def _is_state_dict(obj: Any) -> bool:
    return (
        isinstance(obj, Mapping)
        and len(obj) > 0
        and all(isinstance(k, str) and isinstance(v, Tensor) for k, v in obj.items())
    )


def unwrap_state_dict(obj: Any, source: str = "checkpoint") -> dict[str, Tensor]:
    """The state dict inside a loaded checkpoint.

    ``obj`` is a state dict itself or holds one under a :data:`WRAPPER_KEYS` entry (the first found wins).
    A ``module.`` prefix on every key (DistributedDataParallel) is removed, as timm does.

    Args:
        obj: what :func:`read_checkpoint` returned.
        source: name of the file, for messages.

    Raises:
        ValueError: no ``{str: Tensor}`` mapping found; the message lists the top-level entries.
    """
    state = obj
    if isinstance(obj, Mapping) and not _is_state_dict(obj):
        state = next((obj[k] for k in WRAPPER_KEYS if _is_state_dict(obj.get(k))), None)
    if not _is_state_dict(state):
        found = sorted(map(str, obj))[:10] if isinstance(obj, Mapping) else type(obj).__name__
        raise ValueError(
            f"{source} holds no state dict: expected a {{name: tensor}} mapping, or one under any of "
            f"{', '.join(WRAPPER_KEYS)}; found {found}"
        )
    state = dict(state)
    if common_prefix(state, "module."):
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def read_state_dict(path: str | Path, trusted: bool = False) -> dict[str, Tensor]:
    """Read a weight file and unwrap its state dict (:func:`read_checkpoint` + :func:`unwrap_state_dict`).

    Accepts plain state dicts, timm checkpoints (``state_dict`` / ``model`` / ``state_dict_ema``),
    official MiT ImageNet files (``mit_b*.pth``), SegFormer ADE20K files (``state_dict`` with
    ``backbone.*`` and ``decode_head.*``), published Trans4Map/SMNet training checkpoints
    (``model_state`` with ``module.*``) and t4m checkpoints (``state_dict`` with ``net.*``).

    Returns:
        ``{key: tensor}`` on the CPU, a shared ``module.`` prefix removed.
    """
    return unwrap_state_dict(read_checkpoint(path, trusted=trusted), source=str(path))


def read_t4m_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a t4m checkpoint (written by ``t4m-train`` or ``t4m-convert``) from a local file.

    Converted checkpoints load with the safe reader; t4m-train's Lightning checkpoints store optimiser
    factories and are fully unpickled, as they are the user's own files.

    Returns:
        The checkpoint dict, with at least ``state_dict`` (``net.*`` keys) and ``t4m_config``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable, or not a t4m checkpoint (e.g. a published one, which needs converting).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Checkpoint not found: {path}. Pass ckpt_path=PATH to a .ckpt file.")
    checkpoint = read_checkpoint(path, trusted=True)
    if (
        not isinstance(checkpoint, Mapping)
        or T4M_CONFIG_KEY not in checkpoint
        or "state_dict" not in checkpoint
    ):
        raise ValueError(
            f"{path} is not a t4m-train checkpoint (no '{T4M_CONFIG_KEY}' / 'state_dict' entries); "
            "published Trans4Map/SMNet checkpoints need converting first: t4m-convert PUBLISHED.pth OUT.ckpt"
        )
    return dict(checkpoint)
