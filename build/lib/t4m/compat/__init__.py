"""Loading the weight files users already have: backbone files, published checkpoints, maxH indices.

- :mod:`t4m.compat.formats`: read a file safely (``weights_only``) and unwrap its state dict.
- :mod:`t4m.compat.keys`: key-renaming rules and layout recognition.
- :mod:`t4m.compat.loading`: strict loading with one clear error (:func:`load_state_dict`), picking the
  backbone part of any file (:func:`backbone_state_from`).
- :mod:`t4m.compat.trans4map`: published Trans4Map / SMNet checkpoints <-> t4m's Trans4Map.
- :mod:`t4m.compat.maxh`: published maxH indices (inlier pixels) <-> flat pixel indices.
"""

from t4m.compat.formats import read_checkpoint, read_state_dict, read_t4m_checkpoint, unwrap_state_dict
from t4m.compat.loading import CheckpointMismatchError, LoadReport, backbone_state_from, load_state_dict
from t4m.compat.maxh import pixels_to_published_indices, published_indices_to_pixels
from t4m.compat.trans4map import (
    infer_published_config,
    load_published_checkpoint,
    load_published_model,
    published_to_t4m,
    t4m_to_published,
)

__all__ = [
    "CheckpointMismatchError",
    "LoadReport",
    "backbone_state_from",
    "infer_published_config",
    "load_published_checkpoint",
    "load_published_model",
    "load_state_dict",
    "pixels_to_published_indices",
    "published_indices_to_pixels",
    "published_to_t4m",
    "read_checkpoint",
    "read_state_dict",
    "read_t4m_checkpoint",
    "t4m_to_published",
    "unwrap_state_dict",
]
