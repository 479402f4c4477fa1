"""Rebuilding a trained model from a t4m checkpoint (``t4m-train`` or ``t4m-convert`` output).

A t4m checkpoint stores the weights (``state_dict``, ``net.*`` keys) beside the resolved run config
(:data:`t4m.training.callbacks.CONFIG_KEY`), whose ``model`` node instantiates the Lightning task.
``t4m-eval`` and :func:`t4m.load_model` both rebuild the task here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

from t4m.compat.formats import read_t4m_checkpoint

__all__ = ["WEIGHT_FILE_KEYS", "build_task", "load_model", "load_task", "run_config"]

WEIGHT_FILE_KEYS: tuple[str, ...] = ("pretrained", "encoder_from")
"""Model-config entries naming weight files read at construction (backbone weights, a frozen encoder's
run); cleared when rebuilding from a checkpoint, whose ``state_dict`` holds every weight, so a checkpoint
loads on a machine without those files."""


def run_config(checkpoint: Mapping[str, Any]) -> DictConfig:
    """The resolved run config stored in a t4m checkpoint (what ``t4m-train`` composed)."""
    from t4m.training.callbacks import CONFIG_KEY

    return OmegaConf.create(checkpoint[CONFIG_KEY])


def _clear_weight_files(node: Any) -> None:
    if isinstance(node, DictConfig):
        for key in list(node.keys()):
            if key in WEIGHT_FILE_KEYS:
                node[key] = None
            else:
                _clear_weight_files(node[key])


def build_task(checkpoint: Mapping[str, Any], exclude_labels: Sequence[int] | None = None) -> nn.Module:
    """The Lightning task (a :class:`~t4m.training.tasks.MapTask`) of a read t4m checkpoint, weights loaded.

    Args:
        checkpoint: what :func:`t4m.compat.read_t4m_checkpoint` returned.
        exclude_labels: labels the task's metrics leave out of their means (None: the stored ones).

    Raises:
        RuntimeError: the weights do not fit the stored config (missing or unexpected keys, shapes).
    """
    import hydra

    model_cfg = run_config(checkpoint).model
    _clear_weight_files(model_cfg)
    if exclude_labels is not None:
        model_cfg.exclude_labels = list(exclude_labels)
    task = hydra.utils.instantiate(model_cfg)
    task.load_state_dict(checkpoint["state_dict"])
    return task


def load_task(ckpt_path: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """The Lightning task of a t4m checkpoint, in eval mode on ``map_location`` (``task(batch)`` maps a
    training-style batch dict; see :func:`load_model` for the errors)."""
    task = build_task(read_t4m_checkpoint(ckpt_path))
    return task.to(map_location).eval()


def load_model(ckpt_path: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """The trained mapping model of a ``t4m-train`` checkpoint, in eval mode, ready for inference.

    For ``model=trans4map`` runs (and ``t4m-convert`` output) this is a
    :class:`~t4m.models.trans4map.Trans4Map`, for ``model=smnet`` runs an :class:`~t4m.models.baselines.SMNet`
    (a Trans4Map with a frozen encoder)::

        out = model(rgb, depth, pose, intrinsics, world_shift)
        # rgb (B, T, 3, H, W) uint8 (or float in [0, 255]); depth (B, T, H, W) z-depth in metres (0: none);
        # pose (B, T, 4, 4) OpenCV camera-to-world, metres; intrinsics (3, 3) or (B, 3, 3) pixels;
        # world_shift (B, 3) metres, world [x, y, z] of map cell (0, 0).
        # out.logits (B, 13, Hm, Wm), out.observed (B, Hm, Wm) bool; labels: out.logits.argmax(1)

    with (Hm, Wm) and metres per cell of the run's ``data.map_size`` / ``data.resolution``
    (``model.map_size``, ``model.projector.resolution``); ``model.infer_tour`` streams a whole tour onto a
    floor map. The top-down pipelines (``seg_proj``: :class:`~t4m.models.baselines.SegProj`, ``proj_seg``:
    :class:`~t4m.models.baselines.ProjSeg`, ``seg_gt_proj``: :class:`~t4m.models.baselines.SegGtProj`) take
    ``model(frames, intrinsics, world_shift)`` with ``frames`` a dict of those tensors (see
    :mod:`t4m.models.baselines.mapper`). Run it under ``torch.no_grad()``; :func:`t4m.viz.map_figure` draws
    its prediction.

    Args:
        ckpt_path: a t4m checkpoint, e.g. ``RUN/checkpoints/last.ckpt``.
        map_location: device to put the model on (``"cpu"``, ``"cuda"``, ...).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a t4m checkpoint; for a published Trans4Map checkpoint the message names
            :func:`t4m.compat.load_published_model` and ``t4m-convert``.
        RuntimeError: the weights do not fit the stored config.
    """
    return load_task(ckpt_path, map_location).net
