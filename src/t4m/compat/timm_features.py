"""Classifier weight files of timm models (Swin, ConvNeXt, ResNet, ...) -> their ``features_only`` models.

timm's feature wrappers rename the modules they flatten (``stages.0`` -> ``stages_0``) and leave out the
classifier and the final norm, so a classifier checkpoint does not load into them as it is. Here the file
goes through the model family's own ``checkpoint_filter_fn`` (which converts official Swin / ConvNeXt
releases to timm's layout), keys are renamed to the feature model's, and keys that belong to the
classifier model but not to its features are dropped; the result is then loaded strictly by
:func:`t4m.compat.load_state_dict`, so any other difference ends in its one clear error.

timm's own file loader (``pretrained_cfg_overlay=dict(file=...)``) is not used: it raises torch's raw
``load_state_dict`` error on a mismatch and cannot do a reported partial load.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Mapping
from typing import Any

import timm
import torch
from torch import Tensor, nn

__all__ = ["feature_key", "timm_state_to_features"]

log = logging.getLogger(__name__)


def feature_key(key: str, feature_keys: set[str]) -> str:
    """The key a classifier-model key has in a timm feature model (``stages.0.x`` -> ``stages_0.x``);
    the key itself if the feature model has it or no renaming finds it."""
    if key in feature_keys:
        return key
    head, _, rest = key.partition(".")
    index, _, tail = rest.partition(".")
    flattened = f"{head}_{index}.{tail}"
    return flattened if tail and flattened in feature_keys else key


def timm_state_to_features(
    state: Mapping[str, Tensor], feature_net: nn.Module, model_name: str, create_kwargs: Mapping[str, Any]
) -> dict[str, Tensor]:
    """Rename a timm classifier state dict (or an official release timm converts) to a feature model's keys.

    Args:
        state: the file's state dict, unwrapped (``module.`` removed).
        feature_net: ``timm.create_model(model_name, features_only=True, **create_kwargs)``.
        model_name: the timm model name.
        create_kwargs: the keyword arguments the feature model was built with (``out_indices`` and
            ``in_chans``-style arguments included; ``out_indices`` is ignored for the classifier model).

    Returns:
        ``{key: tensor}`` in ``feature_net``'s key names, without the classifier model's keys the feature
        model does not use (classifier, final norm). Keys neither model has are kept, so a strict load
        reports them.
    """
    kwargs = {k: v for k, v in create_kwargs.items() if k not in ("out_indices", "feature_cls")}
    with torch.device("meta"):  # shapes only: no memory, no initialisation
        classifier_model = timm.create_model(model_name, pretrained=False, **kwargs)
    module = sys.modules[timm.models.model_entrypoint(model_name).__module__]
    filter_fn = getattr(module, "checkpoint_filter_fn", None)
    converted = dict(filter_fn(dict(state), classifier_model)) if filter_fn is not None else dict(state)
    model_keys = set(classifier_model.state_dict())
    feature_keys = set(feature_net.state_dict())
    renamed: dict[str, Tensor] = {}
    dropped: list[str] = []
    for key, value in converted.items():
        new = feature_key(key, feature_keys)
        if new not in feature_keys and key in model_keys:
            dropped.append(key)
        else:
            renamed[new] = value
    log.info(
        "%s weights: %d keys renamed to its feature model, %d classifier-model keys dropped (%s)",
        model_name,
        len(renamed),
        len(dropped),
        ", ".join(sorted({k.split(".")[0] + ".*" for k in dropped})) or "none",
    )
    return renamed
