"""Key-mapping rules between the weight layouts users have and t4m's modules.

A state dict is a flat ``{dotted.key: Tensor}`` mapping. The rules here only rename keys (never touch a
tensor): taking the part under a prefix, prefixing, and aligning a source's keys to a module's keys when
the two differ by a leading prefix on either side (``backbone.X`` -> ``model.X``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from torch import Tensor

__all__ = [
    "CLASSIFIER_PREFIXES",
    "BackboneLayout",
    "add_prefix",
    "align_prefix",
    "backbone_layout",
    "common_prefix",
    "split_prefix",
]

StateDict = dict[str, Tensor]

CLASSIFIER_PREFIXES: tuple[str, ...] = ("head.", "head_dist.", "fc.", "classifier.")
"""Image-classifier keys of ImageNet files (``mit_b*.pth``: ``head.*``), dropped when loading features."""


def split_prefix(state: Mapping[str, Tensor], prefix: str) -> tuple[StateDict, StateDict]:
    """(keys under ``prefix`` with it removed, all other entries unchanged)."""
    inside = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    outside = {k: v for k, v in state.items() if not k.startswith(prefix)}
    return inside, outside


def add_prefix(state: Mapping[str, Tensor], prefix: str) -> StateDict:
    """Every key with ``prefix`` in front."""
    return {prefix + k: v for k, v in state.items()}


def common_prefix(keys: Iterable[str], prefix: str) -> bool:
    """Whether every key (at least one) starts with ``prefix``."""
    keys = list(keys)
    return bool(keys) and all(k.startswith(prefix) for k in keys)


def _prefixes(key: str) -> Iterable[tuple[str, str]]:
    """(prefix, rest) for every split of a dotted key at a dot, the empty prefix first."""
    parts = key.split(".")
    for i in range(len(parts)):
        yield ".".join(parts[:i]) + ("." if i else ""), ".".join(parts[i:])


def align_prefix(source: Iterable[str], target: Iterable[str]) -> tuple[str, str]:
    """The renaming (strip, add) that maps the most source keys onto target keys.

    A source key ``strip + rest`` becomes ``add + rest``; both prefixes end at a dot (or are empty).
    E.g. SegFormer's ``backbone.block1.0.attn.q.weight`` and t4m's feature model key
    ``model.block1.0.attn.q.weight`` give ``("backbone.", "model.")``. Ties go to the shortest prefixes;
    when nothing matches the identity ``("", "")`` is returned (the loader then reports every key).
    """
    by_rest: dict[str, list[str]] = {}
    for key in target:
        for add, rest in _prefixes(key):
            by_rest.setdefault(rest, []).append(add)
    votes: Counter[tuple[str, str]] = Counter()
    for key in source:
        for strip, rest in _prefixes(key):
            for add in by_rest.get(rest, ()):
                votes[strip, add] += 1
    if not votes:
        return "", ""
    return max(votes, key=lambda pair: (votes[pair], -len(pair[0]) - len(pair[1])))


@dataclass(frozen=True)
class BackboneLayout:
    """Where the backbone weights sit in a file of a known format.

    Attributes:
        name: format name (shown in messages and logs).
        prefix: prefix of the backbone keys in the file ("" for a bare backbone state dict).
        ignored: prefixes, relative to ``prefix``, of keys beside the backbone that are dropped on purpose
            (a classifier, a decode head) when the target module has no such key.
    """

    name: str
    prefix: str
    ignored: tuple[str, ...] = ()


def backbone_layout(keys: Iterable[str]) -> BackboneLayout:
    """Recognise the layout of a state dict from its keys (already unwrapped and without ``module.``).

    - ``t4m-checkpoint``: a t4m-train / t4m-convert checkpoint (``net.encoder.backbone.*``).
    - ``t4m-model``: a :class:`~t4m.models.trans4map.Trans4Map` state (``encoder.backbone.*``).
    - ``trans4map-published``: a published Trans4Map model (``encoder.<MiT key>`` beside ``rnn.*`` /
      ``decoder.*``); the head keys ``encoder.linear_*`` are not backbone keys.
    - ``segformer``: SegFormer ADE20K / mmseg files and t4m encoders (``backbone.*`` beside
      ``decode_head.*`` / ``auxiliary_head.*`` / ``head.*``, all outside the prefix).
    - ``plain``: a bare backbone state dict, timm checkpoints and the official ``mit_b*.pth`` files, whose
      classifier ``head.*`` is dropped.
    """
    keys = list(keys)
    if any(k.startswith("net.encoder.backbone.") for k in keys):
        return BackboneLayout("t4m-checkpoint", "net.encoder.backbone.")
    if any(k.startswith("encoder.backbone.") for k in keys):
        return BackboneLayout("t4m-model", "encoder.backbone.")
    if any(k.startswith("encoder.") for k in keys) and any(k.startswith(("rnn.", "decoder.")) for k in keys):
        return BackboneLayout("trans4map-published", "encoder.", ignored=("linear_",))
    if any(k.startswith("backbone.") for k in keys):
        return BackboneLayout("segformer", "backbone.")
    return BackboneLayout("plain", "", ignored=CLASSIFIER_PREFIXES)
