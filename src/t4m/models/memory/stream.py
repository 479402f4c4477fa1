"""Forward-only accumulation of a whole tour streamed in chunks of frames, in bounded memory.

A tour of any length is given as a sequence of chunks (each a few frames' features and the entries of their
projection, max-height winners or soft).
Only the map states (D x ``num_states`` tensors of B * Hm * Wm x H) and one chunk are held at a time:

1. forward pass: the forward directions run over the chunks in order, each chunk's frames t = 0..t_k-1,
   carrying their states from chunk to chunk;
2. backward pass (bidirectional memories only): the chunks are read again in reverse order and the
   backward directions run over each chunk's frames t = t_k-1..0.

This is exactly the update sequence of the all-in-memory ``memory.accumulate(features, plan)`` on the
concatenated frames, so the result is the same (up to floating-point summation order); then the memory's
head applies once. The chunk sequence only needs ``len`` and indexing (e.g. a lazy loader that reads chunk
k from disk on ``chunks[k]``), so that it can be read twice, the second time backwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from t4m.models.memory.base import AllocentricMemory, check_indices_shape
from t4m.models.memory.sampling import Entries, observed_entries, read_observed
from t4m.models.memory.scan import scan, zero_states


class MemoryChunk(NamedTuple):
    """A chunk of a tour as the memory reads it (:meth:`from_indices` for max-height winners).

    Attributes:
        features: (B, t, C, h, w) egocentric features of t consecutive frames.
        entries: the observed entries of their projection onto the (Hm, Wm) map
            (:class:`~t4m.models.memory.sampling.ObservedEntries` or :class:`t4m.geometry.SequenceSplat`).
        observed: (B, Hm, Wm) bool, some frame of the chunk sees the cell.
    """

    features: Tensor
    entries: Entries
    observed: Tensor

    @classmethod
    def from_indices(
        cls, features: Tensor, indices: Tensor, image_size: tuple[int, int], map_size: tuple[int, int]
    ) -> MemoryChunk:
        """The chunk of features (B, t, C, h, w) and their max-height winners ``indices`` (B, t, Hm * Wm)
        (flat pixels v * W + u of (H, W) = ``image_size`` frames, -1 none) on a (Hm, Wm) = ``map_size``
        map."""
        check_indices_shape(indices, map_size)
        observed = (indices >= 0).any(dim=1).view(indices.shape[0], *map_size)
        return cls(features, observed_entries(indices, image_size), observed)


class StreamedMemory(NamedTuple):
    """Result of :func:`stream_memory`.

    Attributes:
        memory: (B, out_channels, Hm, Wm) the memory after the head.
        observed: (B, Hm, Wm) bool, some frame of the tour sees the cell.
    """

    memory: Tensor
    observed: Tensor


@torch.no_grad()
def stream_memory(
    memory: AllocentricMemory, chunks: Sequence[MemoryChunk], map_size: tuple[int, int]
) -> StreamedMemory:
    """Accumulate a tour chunk by chunk (forward pass, then a reverse pass for the backward directions).

    Args:
        memory: any registered memory (an :class:`~t4m.models.memory.base.AllocentricMemory`).
        chunks: the tour's chunks in time order; read once forwards and, for bidirectional memories, once
            backwards (``chunks[k]`` for k = K-1..0).
        map_size: (Hm, Wm) of the map, in cells (any size, e.g. a whole floor).

    Returns:
        :class:`StreamedMemory`: memory (B, out_channels, Hm, Wm) and observed (B, Hm, Wm).

    Raises:
        ValueError: if there are no chunks or a chunk's map disagrees with the map size.
    """
    if len(chunks) == 0:
        raise ValueError("stream_memory needs at least one chunk of frames")
    directions = memory.directions()
    states: list = [None] * len(directions)
    observed = None
    batch = 0
    first_pass = True
    for reverse in (False, True):
        selected = [d for d, direction in enumerate(directions) if direction.reverse == reverse]
        if not selected:
            continue
        order = range(len(chunks) - 1, -1, -1) if reverse else range(len(chunks))
        for k in order:
            chunk = chunks[k]
            batch = chunk.entries.batch_frames[0]
            if tuple(chunk.observed.shape) != (batch, *map_size):
                raise ValueError(
                    f"tour chunk {k} is projected onto a map of {tuple(chunk.observed.shape[1:])} cells, "
                    f"not the tour's {tuple(map_size)}"
                )
            rows = batch * map_size[0] * map_size[1]
            entries = read_observed(chunk.features, chunk.entries)
            part = [directions[d] for d in selected]
            initial = [states[d] for d in selected]
            if initial[0] is None:
                initial = zero_states(part, rows, entries.values)
            for d, new in zip(selected, scan(part, entries, rows, initial), strict=True):
                states[d] = new
            if first_pass:
                observed = chunk.observed if observed is None else observed | chunk.observed
        first_pass = False
    out = memory.finish(directions, states, batch, map_size)
    return StreamedMemory(memory=out, observed=observed)
