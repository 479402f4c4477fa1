"""What the loaders hand on: frames, one crop's sample and the batch a task receives, as typed dicts.

Each key is declared once, with its shape, dtype and unit as an :class:`~t4m.layout.schema.Field` in its
annotation (:func:`fields` lists them). :class:`Frames` is what :func:`t4m.layout.read_frames` returns (and,
with a leading 1, a tour chunk); :class:`Sample` is one crop of :class:`t4m.data.smnet.SMNetCrops`;
:class:`Batch` is ``default_collate`` of samples: the same keys, every tensor with a leading batch size ``B``.
"""

from dataclasses import replace
from typing import Annotated, NotRequired, TypedDict, get_args, get_origin, get_type_hints

from torch import Tensor

from t4m.layout.schema import Field

__all__ = ["Batch", "Frames", "Sample", "fields"]


def _spec(shape: tuple[int | str, ...], dtype: str, unit: str, doc: str) -> Field:
    """A field's description in an annotation (its key is the annotated name)."""
    return Field("", shape, dtype, unit, doc)


class Frames(TypedDict):
    """Frames as the loaders read them (:func:`t4m.layout.read_frames`)."""

    rgb: NotRequired[Annotated[Tensor, _spec(("T", 3, "H", "W"), "uint8", "0-255", "RGB frames")]]
    depth: Annotated[Tensor, _spec(("T", "H", "W"), "float32", "m", "z-depth, 0 = no depth")]
    pose: Annotated[Tensor, _spec(("T", 4, 4), "float32", "m", "OpenCV camera-to-world matrices")]
    semantic: NotRequired[
        Annotated[Tensor, _spec(("T", "H", "W"), "uint8", "label", "per-pixel labels, where stored")]
    ]


class _Crop(Frames):
    """The tensors of a crop beside its frames (shared by :class:`Sample` and :class:`Batch`)."""

    intrinsics: Annotated[Tensor, _spec((3, 3), "float32", "px", "pinhole matrix")]
    world_shift: Annotated[Tensor, _spec((3,), "float32", "m", "world [x, y, z] of map cell (0, 0)")]
    semmap: Annotated[Tensor, _spec(("Hm", "Wm"), "int64", "label", "ground-truth top-down labels")]
    observed: Annotated[Tensor, _spec(("Hm", "Wm"), "bool", "mask", "cells the ground truth counts")]
    indices: NotRequired[
        Annotated[
            Tensor,
            _spec(("T", "Hm * Wm"), "int64", "pixel", "precomputed projection: flat pixel per cell, -1 none"),
        ]
    ]
    features: NotRequired[
        Annotated[Tensor, _spec(("T", "C", "h", "w"), "float32", "", "stored egocentric features, no rgb")]
    ]


class Sample(_Crop):
    """One training crop (:class:`t4m.data.smnet.SMNetCrops`): ``T`` frames and the map they observe.

    ``rgb`` is absent when the images are not read (stored ``features`` instead), ``semantic`` unless the
    crop file stores per-pixel labels and the pipeline trains on them, ``indices`` unless
    ``data.projection=precomputed``. Keys, shapes and units: :func:`fields` of this class.
    """

    name: Annotated[str, _spec((), "str", "", "crop name {env}_{k}")]


class Batch(_Crop):
    """The batch a task receives: :class:`Sample`'s keys, each tensor with a leading batch size ``B``.

    E.g. ``rgb`` (B, T, 3, H, W) uint8, ``depth`` (B, T, H, W) metres, ``pose`` (B, T, 4, 4),
    ``intrinsics`` (B, 3, 3), ``world_shift`` (B, 3) metres, ``semmap`` / ``observed`` (B, Hm, Wm), and
    ``name`` the B crop names. Keys, shapes and units: :func:`fields` of this class.
    """

    name: Annotated[list[str], _spec(("B",), "str", "", "crop names {env}_{k}")]


def fields(record: type) -> tuple[Field, ...]:
    """The declared :class:`~t4m.layout.schema.Field` of every key of ``Frames``, ``Sample`` or ``Batch``.

    Keys in declaration order; ``required`` is False for the keys a dict may lack. A :class:`Batch`'s
    tensor shapes get their leading ``B``.
    """
    hints = get_type_hints(record, include_extras=True)
    out = []
    for key, hint in hints.items():
        annotated = get_args(hint)[0] if get_origin(hint) is NotRequired else hint
        spec = annotated.__metadata__[0]
        shape = ("B", *spec.shape) if record is Batch and key != "name" else spec.shape
        out.append(replace(spec, key=key, shape=shape, required=key in record.__required_keys__))
    return tuple(out)
