"""Published Trans4Map / SMNet training checkpoints <-> t4m's :class:`~t4m.models.trans4map.Trans4Map`.

A published checkpoint is a torch pickle ``{'model_state', 'optimizer_state', 'scheduler_state', 'epoch',
'iter', 'best_iou'}`` whose ``model_state`` keys carry DDP's ``module.`` prefix. Key mapping (only names
change, never tensors):

=====================================================  ==========================================
published (``module.`` optional)                        t4m ``Trans4Map``
=====================================================  ==========================================
``encoder.<MiT key>`` (``patch_embed1.proj.weight``)   ``encoder.backbone.model.<MiT key>``
``encoder.linear_c{1..4}.proj.*``, ``linear_fuse.*``   ``encoder.head.linear_*``
``encoder.linear_pred.*``                              dropped (computed, never used, see below)
``rnn.*``, ``rnn_r.*``, ``fuse.*``                     ``memory.rnn.*``, ``memory.rnn_r.*``, ``memory.fuse.*``
``decoder.layer.*``, ``decoder.obj_layer.*``           ``decoder.layer.*``, ``decoder.obj_layer.*``
=====================================================  ==========================================

The published encoder ends in ``linear_pred`` (Conv2d(64, 13, 1)) whose output it throws away: the
64-channel ``linear_fuse`` output is what the memory receives. t4m's head (``fuse="trans4map"``) has no
``linear_pred``, so :func:`published_to_t4m` drops those two keys and :func:`t4m_to_published` writes zeros
there (the published code needs the keys to load but never uses the values).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from torch import Tensor

from t4m.compat.formats import read_checkpoint, unwrap_state_dict
from t4m.compat.keys import add_prefix, split_prefix
from t4m.compat.loading import LoadReport, load_state_dict
from t4m.constants import MAP_RESOLUTION

if TYPE_CHECKING:
    from t4m.models.trans4map import Trans4Map

__all__ = [
    "PUBLISHED_CHECKPOINT_KEYS",
    "infer_published_config",
    "load_published_checkpoint",
    "load_published_model",
    "published_to_t4m",
    "read_published_state",
    "t4m_to_published",
]

PUBLISHED_CHECKPOINT_KEYS: tuple[str, ...] = (
    "model_state",
    "optimizer_state",
    "scheduler_state",
    "epoch",
    "iter",
    "best_iou",
)
"""Entries of a published Trans4Map / SMNet training checkpoint."""

_DDP = "module."
_HEAD_KEY = re.compile(r"linear_(c\d+\.proj|fuse)\.(weight|bias)$")
_DROPPED_HEAD = "linear_pred."
_MIT_BLOCK = re.compile(r"^block(\d+)\.(\d+)\.")


def published_to_t4m(state: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Rename a published ``model_state`` to :class:`~t4m.models.trans4map.Trans4Map` keys.

    Args:
        state: published model state, keys with or without the ``module.`` prefix.

    Returns:
        The t4m state (``encoder.backbone.model.*``, ``encoder.head.*``, ``memory.*``, ``decoder.*``),
        without ``encoder.linear_pred.*``. Top-level keys other than ``encoder.*`` and ``decoder.*`` are
        the memory's (``rnn``, ``rnn_r``, ``fuse``).
    """
    state = dict(state)
    if all(k.startswith(_DDP) for k in state):
        state = {k[len(_DDP) :]: v for k, v in state.items()}
    encoder, rest = split_prefix(state, "encoder.")
    decoder, memory = split_prefix(rest, "decoder.")
    head = {k: v for k, v in encoder.items() if _HEAD_KEY.fullmatch(k)}
    backbone = {k: v for k, v in encoder.items() if k not in head and not k.startswith(_DROPPED_HEAD)}
    return {
        **add_prefix(backbone, "encoder.backbone.model."),
        **add_prefix(head, "encoder.head."),
        **add_prefix(memory, "memory."),
        **add_prefix(decoder, "decoder."),
    }


def t4m_to_published(state: Mapping[str, Tensor], num_classes: int | None = None) -> dict[str, Tensor]:
    """Rename a t4m :class:`~t4m.models.trans4map.Trans4Map` state to the published layout (``module.*``).

    The exact inverse of :func:`published_to_t4m`: ``published_to_t4m(t4m_to_published(s)) == s``.
    ``module.encoder.linear_pred.{weight,bias}`` are added as zeros (see the module docstring).

    Args:
        state: Trans4Map state dict (keys ``encoder.*``, ``memory.*``, ``decoder.*``; a ``net.`` prefix of a
            t4m checkpoint is removed).
        num_classes: output channels of the added ``linear_pred``; by default those of the decoder.

    Raises:
        ValueError: keys outside encoder/memory/decoder, a backbone that is not a MiT-style getter model,
            or a head that is not the published one (``fuse="trans4map"``).
    """
    state = dict(state)
    if all(k.startswith("net.") for k in state):
        state = {k[len("net.") :]: v for k, v in state.items()}
    backbone, rest = split_prefix(state, "encoder.backbone.model.")
    head, rest = split_prefix(rest, "encoder.head.")
    memory, rest = split_prefix(rest, "memory.")
    decoder, rest = split_prefix(rest, "decoder.")
    if rest:
        raise ValueError(
            f"cannot export {len(rest)} keys to the published layout (expected encoder.backbone.model.*, "
            f"encoder.head.*, memory.*, decoder.*): {', '.join(list(rest)[:5])}"
        )
    odd = [k for k in head if not _HEAD_KEY.fullmatch(k)]
    if odd:
        raise ValueError(
            f"the published encoder has the fuse='trans4map' head (linear_c*.proj, linear_fuse conv with "
            f"bias); this model's head has {', '.join(odd[:5])}"
        )
    fuse = head["linear_fuse.weight"]
    classes = num_classes if num_classes is not None else decoder["obj_layer.3.weight"].shape[0]
    pred = {
        "linear_pred.weight": fuse.new_zeros(classes, fuse.shape[0], 1, 1),
        "linear_pred.bias": fuse.new_zeros(classes),
    }
    published = {
        **add_prefix(backbone, "encoder."),
        **add_prefix(head, "encoder."),
        **add_prefix(pred, "encoder."),
        **memory,
        **add_prefix(decoder, "decoder."),
    }
    return add_prefix(published, _DDP)


def infer_published_config(state: Mapping[str, Tensor]) -> dict[str, Any]:
    """Architecture of a published model, read from its key names and shapes.

    Args:
        state: published ``model_state`` (``module.`` optional) or a t4m Trans4Map state.

    Returns:
        ``dict(backbone="mit_bX" | None, memory="bam" | "gru", head_dim=D, ego_channels=64,
        hidden_size=256, num_classes=13)``; ``backbone`` is None when the state has no MiT encoder (SMNet
        checkpoints hold only the memory and decoder).

    Raises:
        ValueError: no memory GRU or decoder, or MiT stages matching no MiT size.
    """
    from t4m.models.backbones import MIT_ARCHS

    t4m = published_to_t4m(state) if not any(k.startswith("memory.") for k in state) else dict(state)
    if "memory.rnn.weight_hh" not in t4m or "decoder.obj_layer.3.weight" not in t4m:
        raise ValueError(
            "not a Trans4Map/SMNet model state: expected rnn.weight_hh and decoder.obj_layer.3.weight keys, "
            f"got {', '.join(list(state)[:5])} ..."
        )
    backbone, _ = split_prefix(t4m, "encoder.backbone.model.")
    config: dict[str, Any] = dict(
        backbone=None,
        memory="bam" if any(k.startswith("memory.rnn_r.") for k in t4m) else "gru",
        head_dim=None,
        ego_channels=int(t4m["memory.rnn.weight_ih"].shape[1]),
        hidden_size=int(t4m["memory.rnn.weight_hh"].shape[1]),
        num_classes=int(t4m["decoder.obj_layer.3.weight"].shape[0]),
    )
    if not backbone:
        return config
    depths = [0, 0, 0, 0]
    for key in backbone:
        match = _MIT_BLOCK.match(key)
        if match and 1 <= int(match.group(1)) <= 4:
            stage = int(match.group(1)) - 1
            depths[stage] = max(depths[stage], int(match.group(2)) + 1)
    dims = [
        int(backbone[f"patch_embed{s}.proj.weight"].shape[0])
        if f"patch_embed{s}.proj.weight" in backbone
        else 0
        for s in range(1, 5)
    ]
    arch = dict(embed_dims=tuple(dims), depths=tuple(depths))
    name = next((n for n, a in MIT_ARCHS.items() if a == arch), None)
    if name is None:
        raise ValueError(
            f"the encoder's stages (dims {dims}, depths {depths}) match no MiT size ("
            + "; ".join(
                f"{n}: dims {list(a['embed_dims'])}, depths {list(a['depths'])}" for n, a in MIT_ARCHS.items()
            )
            + "); "
            "pass the backbone explicitly"
        )
    config["backbone"] = name
    config["head_dim"] = int(t4m["encoder.head.linear_c1.proj.weight"].shape[0])
    return config


def read_published_state(path: str | Path, trusted: bool = False) -> dict[str, Tensor]:
    """The ``model_state`` of a published checkpoint file, in t4m key names (:func:`published_to_t4m`)."""
    return published_to_t4m(unwrap_state_dict(read_checkpoint(path, trusted=trusted), source=str(path)))


def load_published_checkpoint(
    path: str | Path, model: Trans4Map, strict: bool = True, trusted: bool = False
) -> LoadReport:
    """Load a published Trans4Map / SMNet checkpoint file into a t4m Trans4Map.

    Args:
        path: the published ``.pth`` file.
        model: a Trans4Map of the same architecture (see :func:`infer_published_config`).
        strict: refuse any key or shape difference (see :func:`t4m.compat.loading.load_state_dict`).
        trusted: allow full unpickling if the safe reader refuses the file.

    Returns:
        The :class:`~t4m.compat.loading.LoadReport`.
    """
    return load_state_dict(
        model,
        read_published_state(path, trusted=trusted),
        strict=strict,
        source=str(path),
        hint="build the model with the checkpoint's architecture (infer_published_config), or pass "
        "strict=False to load what fits",
    )


def load_published_model(
    path: str | Path,
    map_size: Sequence[int] = (250, 250),
    resolution: float = MAP_RESOLUTION,
    strict: bool = True,
    trusted: bool = False,
) -> Trans4Map:
    """Build the Trans4Map a published checkpoint describes and load it (in eval mode).

    Args:
        path: the published ``.pth`` file.
        map_size: (Hm, Wm) cells of the maps it will predict (the published crops: 250 x 250).
        resolution: metres per cell (0.02 in the published data).
        strict: see :func:`load_published_checkpoint`.
        trusted: allow full unpickling if the safe reader refuses the file.

    Returns:
        The loaded :class:`~t4m.models.trans4map.Trans4Map`, ``.eval()``.

    Raises:
        ValueError: the file holds no MiT encoder (an SMNet checkpoint), or no Trans4Map model state.
    """
    from t4m.models.trans4map import build_trans4map

    state = read_published_state(path, trusted=trusted)
    config = infer_published_config(state)
    if config["backbone"] is None:
        raise ValueError(
            f"{path} holds no MiT encoder (an SMNet checkpoint keeps only the memory and decoder); "
            "t4m builds end-to-end Trans4Map models only"
        )
    model = build_trans4map(
        config["backbone"],
        config["memory"],
        map_size=tuple(int(s) for s in map_size),
        resolution=resolution,
        num_classes=config["num_classes"],
        head_dim=config["head_dim"],
        ego_channels=config["ego_channels"],
        hidden_size=config["hidden_size"],
    )
    load_state_dict(model, state, strict=strict, source=str(path))
    return model.eval()
