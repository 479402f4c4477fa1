"""The first stage of the two-stage pipeline: a frozen encoder's features of every frame, stored once.

:func:`store_crop_features` runs the encoder over every crop file of a dataset (all frames of the file, in
chunks) and writes the features through a :class:`t4m.data.features.FeatureStore`, which reuses what an
earlier run with the same encoder wrote. :func:`load_run_encoder` takes the encoder of a finished t4m run
(e.g. a Seg. -> Proj. segmenter) as the frozen encoder.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import torch
from torch import nn

from t4m.compat.formats import read_t4m_checkpoint
from t4m.compat.keys import split_prefix
from t4m.compat.loading import LoadReport, load_state_dict
from t4m.data.features import FeatureStore
from t4m.data.smnet import DatasetFormatError, read_frames
from t4m.models.trans4map import FrameEncoder

__all__ = ["RUN_ENCODER_PREFIXES", "encode_file", "load_run_encoder", "store_crop_features"]

RUN_ENCODER_PREFIXES: tuple[str, ...] = ("net.segmenter.encoder.", "net.encoder.")
"""Where t4m checkpoints keep an egocentric encoder: a Seg. -> Proj. / Proj. -> Seg. run, a Trans4Map run."""


def load_run_encoder(encoder: nn.Module, path: str | Path) -> LoadReport:
    """Load the egocentric encoder of a finished t4m run (its checkpoint) into ``encoder``, strictly.

    Raises:
        ValueError: the checkpoint holds no encoder under :data:`RUN_ENCODER_PREFIXES`.
        t4m.compat.CheckpointMismatchError: the run's encoder is another architecture (set
            ``model/encoder`` and ``model.modality`` to the run's).
    """
    state = read_t4m_checkpoint(path)["state_dict"]
    for prefix in RUN_ENCODER_PREFIXES:
        part, _ = split_prefix(state, prefix)
        if part:
            return load_state_dict(encoder, part, strict=True, source=f"{path} ({prefix}*)")
    raise ValueError(
        f"{path} holds no egocentric encoder (no keys under {', '.join(RUN_ENCODER_PREFIXES)}): give the "
        "checkpoint of a seg_proj, proj_seg or trans4map run."
    )


@torch.no_grad()
def encode_file(model: FrameEncoder, path: Path, chunk_frames: int = 8) -> torch.Tensor:
    """(T, C, h, w) float features of every frame of a crop file, encoded ``chunk_frames`` at a time on the
    model's device (RGB-D encoders get the depth too)."""
    device = next(model.parameters()).device
    try:
        with h5py.File(path, "r") as f:
            count = int(f["rgb"].shape[0])
            parts = []
            for start in range(0, count, chunk_frames):
                frames = read_frames(f, slice(start, start + chunk_frames))
                rgb = frames["rgb"][None].to(device)
                depth = frames["depth"][None].to(device)
                parts.append(model.encode(rgb, depth)[0].float().cpu())
    except (OSError, KeyError) as err:
        raise DatasetFormatError(f"Cannot read the frames of {path}: {err}") from err
    return torch.cat(parts)


def store_crop_features(
    model: FrameEncoder,
    crops: object,
    store: FeatureStore,
    rank: int = 0,
    world_size: int = 1,
    chunk_frames: int = 8,
) -> dict[str, Path]:
    """Make sure every crop of ``crops`` has its features in ``store``; return ``{crop name: entry}``.

    Args:
        model: the frozen encoder (in eval mode, on its device).
        crops: a crop dataset with ``names`` and ``crop_path(name)`` (:class:`t4m.data.smnet.SMNetCrops`).
        store: where the features go; entries already there are reused, not recomputed.
        rank, world_size: this process shares the encoding with the others (crop ``i`` is encoded by rank
            ``i % world_size``); call a barrier before reading the other ranks' entries.
        chunk_frames: frames encoded at a time.
    """
    entries = {}
    for i, name in enumerate(crops.names):
        path = Path(crops.crop_path(name))
        if i % world_size == rank:
            entries[name] = store.ensure(path, lambda path=path: encode_file(model, path, chunk_frames))
        else:
            entries[name] = store.entry(path)
    return entries
