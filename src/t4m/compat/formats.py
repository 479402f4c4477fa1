"""Reading weight files from disk and unwrapping the state dict inside, whatever wrapper it has.

Files are read with ``torch.load(weights_only=True)``, which cannot run code from the file; NumPy scalars
(the ``best_iou`` of published Trans4Map/SMNet checkpoints) are allowed as well. A file that stores other
Python objects is only fully unpickled when the caller trusts it (``trusted=True``); otherwise the error
says so. Lightning checkpoints that t4m-train wrote before its hyper-parameters were plain values (they
hold omegaconf containers or Hydra's partial factories there) are read safely too:
:func:`read_lightning_checkpoint` stands inert placeholders in for those objects and drops them.
"""

from __future__ import annotations

import collections
import logging
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from t4m.compat.keys import common_prefix

__all__ = [
    "T4M_CONFIG_KEY",
    "WRAPPER_KEYS",
    "LegacyObject",
    "read_checkpoint",
    "read_lightning_checkpoint",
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


class LegacyObject:
    """Stands in for an object of a class the safe reader does not know (an omegaconf container, a Hydra
    partial) while an old t4m checkpoint is read: it records what the file says and runs nothing of the
    original class."""

    def __new__(cls, *args: Any, **kwargs: Any) -> LegacyObject:
        return super().__new__(cls)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args

    def __setstate__(self, state: Any) -> None:
        self.state = state


HPARAMS_KEY = "hyper_parameters"


def _plain_dict(*args: Any) -> dict:
    """Rebuilds a pickled ``defaultdict`` as a plain dict (the safe reader fills plain dicts only)."""
    return {}


_PLAIN_TYPES: dict[str, Any] = {
    **{f"builtins.{t.__name__}": t for t in (list, dict, tuple, set, int, float, str, bool)},
    "collections.OrderedDict": collections.OrderedDict,
    "collections.defaultdict": _plain_dict,
}
"""What old checkpoints name besides their omegaconf / Hydra classes (omegaconf's type metadata, its
resolver cache), read as plain types: nothing of the file's choosing runs."""


def _legacy_paths(obj: Any, path: str = "") -> Iterator[str]:
    """Key paths (``a/b/0``) inside ``obj`` where a :class:`LegacyObject` sits."""
    if isinstance(obj, LegacyObject):
        yield path or "/"
    elif isinstance(obj, Mapping):
        for key, value in obj.items():
            yield from _legacy_paths(value, f"{path}/{key}")
    elif isinstance(obj, list | tuple | set):
        for i, value in enumerate(obj):
            yield from _legacy_paths(value, f"{path}/{i}")


def read_lightning_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a Lightning checkpoint of t4m-train with ``torch.load(weights_only=True)``, old ones included.

    Checkpoints written since t4m stores plain hyper-parameters load directly. Older ones hold omegaconf
    containers or Hydra partials in ``hyper_parameters``; their classes are replaced by inert
    :class:`LegacyObject` placeholders (no code of those classes runs) and the hyper-parameters that needed
    them are dropped (the run config under ``t4m_config`` holds the same values as plain data).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable torch file, or Python objects outside ``hyper_parameters`` (then it
            is not a checkpoint t4m wrote); the message names the path and where the objects sit.
    """
    path = Path(path)
    try:
        checkpoint = read_checkpoint(path)
    except ValueError as err:
        if not isinstance(err.__cause__, Exception) or not _UNSUPPORTED_GLOBAL.search(str(err.__cause__)):
            raise
        names = torch.serialization.get_unsafe_globals_in_checkpoint(path)
        stand_ins = [(_PLAIN_TYPES.get(name, LegacyObject), name) for name in names]
        names = [name for name in names if name not in _PLAIN_TYPES]
        with torch.serialization.safe_globals([*_numpy_safe_globals(), *stand_ins]):
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)
        outside = [p for p in _legacy_paths(checkpoint) if not p.startswith(f"/{HPARAMS_KEY}/")]
        if outside or not isinstance(checkpoint, dict):
            raise ValueError(
                f"{path} stores Python objects ({', '.join(names)}) at {', '.join(outside[:5]) or '/'}, "
                "outside the hyper-parameters where old t4m-train checkpoints held them: it is not a "
                "checkpoint t4m wrote. If you trust it, read it with t4m.compat.read_checkpoint(path, "
                "trusted=True) and re-save its state dict."
            ) from err
        hparams = checkpoint.get(HPARAMS_KEY, {})
        dropped = sorted({p.split("/")[2] for p in _legacy_paths(hparams, f"/{HPARAMS_KEY}")})
        checkpoint[HPARAMS_KEY] = {k: v for k, v in hparams.items() if k not in dropped}
        log.info(
            "%s was written by an older t4m: its hyper-parameters %s held %s and were dropped",
            path,
            dropped,
            names,
        )
    if not isinstance(checkpoint, dict):
        raise ValueError(f"{path} holds a {type(checkpoint).__name__}, not a Lightning checkpoint dict.")
    return checkpoint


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

    Both load with ``torch.load(weights_only=True)`` (:func:`read_lightning_checkpoint`), old t4m-train
    checkpoints with omegaconf or Hydra objects in their hyper-parameters included.

    Returns:
        The checkpoint dict, with at least ``state_dict`` (``net.*`` keys) and ``t4m_config``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: unreadable, or not a t4m checkpoint (e.g. a published one, which needs converting).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Checkpoint not found: {path}. Pass ckpt_path=PATH to a .ckpt file.")
    checkpoint = read_lightning_checkpoint(path)
    if (
        not isinstance(checkpoint, Mapping)
        or T4M_CONFIG_KEY not in checkpoint
        or "state_dict" not in checkpoint
    ):
        if isinstance(checkpoint, Mapping) and "model_state" in checkpoint:
            raise ValueError(
                f"{path} is a published Trans4Map/SMNet checkpoint, not a t4m-train one: load it with "
                "t4m.compat.load_published_model(path), or convert it for t4m-eval with "
                "t4m-convert PUBLISHED.pth OUT.ckpt"
            )
        raise ValueError(
            f"{path} is not a t4m-train checkpoint (no '{T4M_CONFIG_KEY}' / 'state_dict' entries); "
            "published Trans4Map/SMNet checkpoints need converting first: t4m-convert PUBLISHED.pth OUT.ckpt"
        )
    return dict(checkpoint)
