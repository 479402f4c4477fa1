"""Reading egocentric features at the winning pixels of the allocentric cells.

The published pipeline upsamples every (h, w) feature map bilinearly (``align_corners=True``) to the image
size (H, W) and reads it at the winning pixel of each cell.  Here the same values are computed directly, and
only for the observed (batch, frame, cell) entries: pixel (u, v) of an H x W image is the point
``x = 2u / (W - 1) - 1, y = 2v / (H - 1) - 1`` in ``grid_sample``'s normalised coordinates with
``align_corners=True``, i.e. the sub-pixel position ``(u (w - 1) / (W - 1), v (h - 1) / (H - 1))`` of the
feature map, and its feature is the bilinear blend of the four neighbouring feature vectors there, exactly as
``grid_sample`` computes it. All entries of all frames are read with one gather; no upsampled full-size map is
ever built.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import torch
import torch.nn.functional as F
from torch import Tensor

from t4m.geometry.checks import checks_values


class ObservedFeatures(NamedTuple):
    """Features of the observed (batch, frame, cell) entries, grouped by frame.

    Attributes:
        values: (K, C) feature read at the winning pixel of each entry; entries sorted by frame t, then batch
            item b, then cell.
        cells: (K,) long, row of the entry in a flattened (B * Hm * Wm) map: ``b * Hm * Wm + cell``.
        counts: T ints, number of entries of each frame (they sum to K).
    """

    values: Tensor
    cells: Tensor
    counts: list[int]


def pixel_to_grid(pixels: Tensor, image_size: tuple[int, int], dtype: torch.dtype = torch.float32) -> Tensor:
    """Normalised ``grid_sample`` coordinates (``align_corners=True``) of flat pixel indices.

    Args:
        pixels: (...) long flat pixel indices ``v * W + u`` into an H x W image.
        image_size: (H, W) in pixels.
        dtype: floating dtype of the result.

    Returns:
        (..., 2) coordinates ``(x, y)`` in [-1, 1]: ``x = 2u / (W - 1) - 1``, ``y = 2v / (H - 1) - 1``
        (a side of one pixel maps to -1, like ``F.interpolate`` with ``align_corners=True`` does).
    """
    height, width = image_size
    u = (pixels % width).to(dtype)
    v = torch.div(pixels, width, rounding_mode="floor").to(dtype)
    x = 2.0 * u / max(width - 1, 1) - 1.0
    y = 2.0 * v / max(height - 1, 1) - 1.0
    return torch.stack((x, y), dim=-1)


def sample_pixels(features: Tensor, frames: Tensor, pixels: Tensor, image_size: tuple[int, int]) -> Tensor:
    """Bilinear read of feature maps at image pixels, as ``grid_sample(align_corners=True)`` would give.

    Equal to upsampling ``features[frames[k]]`` to ``image_size`` with ``F.interpolate(mode="bilinear",
    align_corners=True)`` and reading pixel ``pixels[k]``, without building the upsampled map.

    Args:
        features: (N, C, h, w) feature maps of N frames.
        frames: (K,) long frame index in [0, N) of each read.
        pixels: (K,) long flat pixel index ``v * W + u`` in [0, H * W) of each read.
        image_size: (H, W) of the images the pixel indices refer to.

    Returns:
        (K, C) features, differentiable with respect to ``features``.
    """
    num_frames, channels, h, w = features.shape
    coord_dtype = torch.float64 if features.dtype == torch.float64 else torch.float32
    grid = pixel_to_grid(pixels, image_size, coord_dtype)
    # grid_sample's unnormalisation for align_corners=True: (x + 1) / 2 * (size - 1)
    ix = (grid[:, 0] + 1.0) * 0.5 * (w - 1)
    iy = (grid[:, 1] + 1.0) * 0.5 * (h - 1)
    x0 = ix.floor().clamp(0, w - 1)
    y0 = iy.floor().clamp(0, h - 1)
    wx = (ix - x0).to(features.dtype)
    wy = (iy - y0).to(features.dtype)
    x0 = x0.long()
    y0 = y0.long()
    x1 = (x0 + 1).clamp(max=w - 1)
    y1 = (y0 + 1).clamp(max=h - 1)
    base = frames * (h * w)
    rows = torch.stack(
        (base + y0 * w + x0, base + y0 * w + x1, base + y1 * w + x0, base + y1 * w + x1), dim=1
    )
    weights = torch.stack(((1 - wy) * (1 - wx), (1 - wy) * wx, wy * (1 - wx), wy * wx), dim=1)
    table = features.permute(0, 2, 3, 1).reshape(num_frames * h * w, channels)
    # a weighted sum of 4 gathered rows per read: autograd keeps only the (K, 4) rows and weights, not the
    # (4, K, C) corner features an index_select-then-multiply would
    return F.embedding_bag(rows, table, per_sample_weights=weights, mode="sum")


class Entries(Protocol):
    """What a memory reads of a projection, found before the features exist: the observed (batch, frame,
    cell) entries sorted by frame t, then batch item b, then cell, and how to read their features.

    Two kinds: :class:`ObservedEntries` (the max-height winners, read bilinearly at the winning pixel) and
    :class:`t4m.geometry.SequenceSplat` (the soft projection, a weighted sum of pixels per entry).

    Attributes:
        cells: (K,) long, row of the entry in a flattened (B * Hm * Wm) map: ``b * Hm * Wm + cell``.
        counts: T ints, number of entries of each frame (they sum to K).
        batch_frames: (B, T) of the frames.
    """

    cells: Tensor
    counts: list[int]
    batch_frames: tuple[int, int]

    def read(self, features: Tensor) -> Tensor:
        """(K, C) feature of every entry from the frames' features (B, T, C, h, w)."""
        ...


class ObservedEntries(NamedTuple):
    """The observed (batch, frame, cell) entries of max-height winners, before any feature is read: what
    depends on the winning pixels alone (it waits for their values on the host), so it can be found before
    the frames are encoded. An :class:`Entries`.

    Attributes:
        frames: (K,) long, row ``b * T + t`` of the entry's frame in the (B * T) feature maps.
        pixels: (K,) long, the winning pixel ``v * W + u`` of each entry.
        cells: (K,) long, row of the entry in a flattened (B * Hm * Wm) map: ``b * Hm * Wm + cell``.
        counts: T ints, number of entries of each frame (they sum to K).
        image_size: (H, W) of the frames the pixels refer to.
        batch_frames: (B, T) of the indices.
    """

    frames: Tensor
    pixels: Tensor
    cells: Tensor
    counts: list[int]
    image_size: tuple[int, int]
    batch_frames: tuple[int, int]

    def read(self, features: Tensor) -> Tensor:
        """(K, C) features (B, T, C, h, w) read bilinearly at each entry's winning pixel
        (:func:`sample_pixels`)."""
        return sample_pixels(features.flatten(0, 1), self.frames, self.pixels, self.image_size)


def observed_entries(indices: Tensor, image_size: tuple[int, int]) -> ObservedEntries:
    """The observed entries of ``indices``, sorted by frame t, then batch item b, then cell.

    Args:
        indices: (B, T, Hm * Wm) long flat pixel index ``v * W + u`` of each cell's winning pixel, -1 where
            the frame does not see the cell.
        image_size: (H, W) of the frames, in pixels.

    Raises:
        ValueError: on a malformed shape, or pixel indices outside [-1, H * W) (a value check: on devices
            other than the CPU only with :func:`t4m.geometry.checks.set_debug_checks`).
        TypeError: if ``indices`` is not an integer tensor.
    """
    if indices.ndim != 3:
        raise ValueError(f"indices must be (B, T, Hm * Wm), got shape {tuple(indices.shape)}")
    if indices.dtype not in (torch.int64, torch.int32):
        raise TypeError(f"indices must be an int64 or int32 tensor of pixel indices, got {indices.dtype}")
    height, width = image_size
    if indices.numel() > 0 and checks_values(indices):
        low, high = (int(v) for v in torch.aminmax(indices))
        if low < -1 or high >= height * width:
            raise ValueError(
                f"indices must be -1 or flat pixel indices in [0, {height * width}) for images of size "
                f"{(height, width)}, got values in [{low}, {high}]"
            )
    batch, steps, num_cells = indices.shape
    indices = indices.long()
    t, b, cell = torch.nonzero(indices.transpose(0, 1) >= 0, as_tuple=True)
    counts = torch.bincount(t, minlength=steps).tolist()
    return ObservedEntries(
        b * steps + t, indices[b, t, cell], b * num_cells + cell, counts, (height, width), (batch, steps)
    )


def read_observed(features: Tensor, entries: Entries) -> ObservedFeatures:
    """Read the egocentric feature of every entry (:meth:`Entries.read`: at its winning pixel, or the
    soft projection's weighted sum).

    Args:
        features: (B, T, C, h, w) egocentric feature maps (typically h = ceil(H / 4), w = ceil(W / 4)) of the
            frames the entries were found for.

    Raises:
        ValueError: if ``features`` is not (B, T, C, h, w) with the entries' B and T.
    """
    if features.ndim != 5:
        raise ValueError(f"features must be (B, T, C, h, w), got shape {tuple(features.shape)}")
    if tuple(features.shape[:2]) != entries.batch_frames:
        raise ValueError(
            f"the projection's frames (B, T) = {entries.batch_frames} must match features (B, T) = "
            f"{tuple(features.shape[:2])}"
        )
    return ObservedFeatures(values=entries.read(features), cells=entries.cells, counts=entries.counts)


def gather_observed(features: Tensor, indices: Tensor, image_size: tuple[int, int]) -> ObservedFeatures:
    """Read the egocentric feature of every observed (batch, frame, cell) entry at its winning pixel:
    :func:`read_observed` of :func:`observed_entries`.

    Args:
        features: (B, T, C, h, w) egocentric feature maps (typically h = ceil(H / 4), w = ceil(W / 4)).
        indices: (B, T, Hm * Wm) long flat pixel index ``v * W + u`` of each cell's winning pixel, -1 where
            the frame does not see the cell.
        image_size: (H, W) of the frames, in pixels.

    Returns:
        The observed entries' features, map rows and per-frame counts (see :class:`ObservedFeatures`).

    Raises:
        ValueError: on malformed shapes or pixel indices outside [-1, H * W).
        TypeError: if ``indices`` is not an integer tensor.
    """
    return read_observed(features, observed_entries(indices, image_size))
