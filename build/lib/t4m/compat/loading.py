"""Strict state-dict loading with one clear error, and picking the backbone part of any weight file."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from torch import Tensor, nn

from t4m.compat.formats import read_state_dict, unwrap_state_dict
from t4m.compat.keys import align_prefix, backbone_layout, split_prefix

__all__ = ["CheckpointMismatchError", "LoadReport", "backbone_state_from", "load_state_dict"]

log = logging.getLogger(__name__)

SHOWN_KEYS = 5
"""How many keys of each kind a message lists."""

STRICT_HINT = "pass strict=False to load what fits (everything else keeps its current values)"


class CheckpointMismatchError(RuntimeError):
    """The weights do not fit the module; the message lists missing, unexpected and mis-shaped keys.

    Attributes:
        report: the :class:`LoadReport` of the refused load (nothing was loaded).
    """

    def __init__(self, message: str, report: LoadReport) -> None:
        super().__init__(message)
        self.report = report


@dataclass(frozen=True)
class LoadReport:
    """What a :func:`load_state_dict` call did.

    Attributes:
        source: where the weights came from (a path or a description).
        target: class name of the module loaded into.
        loaded: keys copied into the module.
        missing: module keys the weights lack (left unchanged).
        unexpected: weight keys the module lacks (skipped).
        mismatched: (key, shape in the weights, shape in the module) of keys whose shapes differ (skipped).
    """

    source: str
    target: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Every module key was loaded and every weight was used."""
        return not (self.missing or self.unexpected or self.mismatched)

    def summary(self) -> str:
        """Counts and the first keys of each kind, one kind per line."""
        lines = [
            f"{self.source} -> {self.target}: {len(self.loaded)} loaded, {len(self.missing)} missing, "
            f"{len(self.unexpected)} unexpected, {len(self.mismatched)} with a size mismatch"
        ]
        if self.missing:
            lines.append(f"  missing in the weights ({len(self.missing)}): {_first(self.missing)}")
        if self.unexpected:
            lines.append(
                f"  unexpected, not in {self.target} ({len(self.unexpected)}): {_first(self.unexpected)}"
            )
        if self.mismatched:
            shown = [f"{k} {tuple(got)} vs {tuple(want)}" for k, got, want in self.mismatched]
            lines.append(f"  size mismatch, weights vs module ({len(self.mismatched)}): {_first(shown)}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


def _first(keys: list[str]) -> str:
    more = len(keys) - SHOWN_KEYS
    return ", ".join(keys[:SHOWN_KEYS]) + (f", ... ({more} more)" if more > 0 else "")


def load_state_dict(
    module: nn.Module,
    state: Mapping[str, Tensor],
    strict: bool = True,
    source: str = "state dict",
    hint: str = STRICT_HINT,
) -> LoadReport:
    """Copy ``state`` into ``module``: all of it, or (``strict=False``) what fits.

    Args:
        module: the module loaded into (its ``state_dict()`` keys are the reference).
        state: ``{key: tensor}`` in the module's key names (see :func:`backbone_state_from`,
            :func:`t4m.compat.trans4map.published_to_t4m`); dtypes are converted by the copy.
        strict: refuse any missing, unexpected or mis-shaped key (nothing is loaded then); with False the
            keys present on both sides with equal shapes are loaded and the rest is reported and logged.
        source: name of the weights in messages (e.g. the file path).
        hint: how to relax the check, appended to the error.

    Returns:
        :class:`LoadReport`.

    Raises:
        CheckpointMismatchError: (a RuntimeError) when ``strict`` and the keys or shapes differ; one message
            with the counts and the first keys of each kind.
    """
    expected = module.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    mismatched = [
        (k, tuple(v.shape), tuple(expected[k].shape))
        for k, v in state.items()
        if k in expected and v.shape != expected[k].shape
    ]
    bad = {k for k, _, _ in mismatched}
    fits = {k: v for k, v in state.items() if k in expected and k not in bad}
    report = LoadReport(source, type(module).__name__, list(fits), missing, unexpected, mismatched)
    if strict and not report.complete:
        raise CheckpointMismatchError(
            f"Cannot load {source} into {report.target} ({len(expected)} keys): the weights do not fit.\n"
            f"{report.summary()}\nHint: {hint}.",
            report,
        )
    module.load_state_dict(fits, strict=False)
    if not report.complete:
        log.warning("partial load (strict=False):\n%s", report.summary())
    return report


def backbone_state_from(
    path_or_state: str | Path | Mapping[str, Tensor], target_module: nn.Module
) -> dict[str, Tensor]:
    """Pick the backbone weights out of a file or state dict, renamed to ``target_module``'s keys.

    The layout is recognised from the keys (:func:`t4m.compat.keys.backbone_layout`): bare backbone /
    timm / official MiT state dicts (classifier ``head.*`` dropped), SegFormer ADE20K files (``backbone.*``;
    ``decode_head.*`` dropped), published Trans4Map checkpoints (``encoder.<MiT key>``; the head
    ``encoder.linear_*`` dropped), t4m models and checkpoints (``[net.]encoder.backbone.*``). The part is
    then aligned to the module's keys by a prefix change (official ``block1.0...`` -> t4m's feature model
    ``model.block1.0...``). Keys that fit nowhere are kept, so a strict :func:`load_state_dict` reports them.

    Args:
        path_or_state: a weight file (read with :func:`t4m.compat.formats.read_state_dict`) or a state dict.
        target_module: the backbone the weights are for (e.g. ``EgocentricEncoder.backbone``).

    Returns:
        ``{key: tensor}`` in ``target_module``'s key names.
    """
    if isinstance(path_or_state, Mapping):
        state = unwrap_state_dict(path_or_state, source="state dict")
    else:
        state = read_state_dict(path_or_state)
    layout = backbone_layout(state)
    part, _ = split_prefix(state, layout.prefix)
    target_keys = set(target_module.state_dict())
    strip, add = align_prefix(part, target_keys)
    renamed: dict[str, Tensor] = {}
    dropped: list[str] = []
    for key, value in part.items():
        new = add + key[len(strip) :] if key.startswith(strip) else key
        if new not in target_keys and key.startswith(layout.ignored):
            dropped.append(key)
        else:
            renamed[new] = value
    log.info(
        "backbone weights: %s layout, %d keys under %r renamed %r -> %r, %d dropped (%s)",
        layout.name,
        len(part),
        layout.prefix,
        strip,
        add,
        len(dropped),
        ", ".join(sorted({k.split(".")[0] + ".*" for k in dropped})) or "none",
    )
    return renamed
