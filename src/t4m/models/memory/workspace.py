"""Scratch memory of the hand-written kernels: buffers reused by every step, and padded row counts.

The kernels (:mod:`t4m.models.memory.kernel`) write every intermediate matrix into a :class:`Workspace`
buffer instead of allocating one per step. On the CPU, low-precision GEMMs run on row counts padded by
:func:`padded_rows`, so that oneDNN's cache of GEMM primitives holds a few hundred shapes, not one per step.
"""

from __future__ import annotations

import torch
from torch import Tensor


class Workspace:
    """Scratch matrices of up to ``rows`` rows, reused by every step of a recurrence.

    A freshly allocated CPU tensor of tens of MB is mapped page by page on first touch (about as long as a
    GEMM of that size takes), and the CPU allocator returns such tensors to the system when they are freed;
    the steps therefore slice the same buffers (n_t <= rows). On CUDA this only saves allocator calls.

    Args:
        rows: the most rows any step needs.
        device: where the buffers live.
        pad_rows: whether the low-precision products run on padded row counts (:func:`padded_rows`; the
            buffers then hold :func:`row_capacity` rows).
    """

    def __init__(self, rows: int, device: torch.device, pad_rows: bool = False) -> None:
        self.rows = row_capacity(rows) if pad_rows else rows
        self.device = device
        self.pad_rows = pad_rows
        self._buffers: dict[tuple[object, ...], Tensor] = {}

    def take(self, key: tuple[object, ...], rows: int, cols: int, dtype: torch.dtype) -> Tensor:
        """A (rows, cols) view of the buffer named ``key``; its contents are whatever was last written."""
        buffer = self._buffers.get(key)
        if buffer is None or buffer.shape[1] != cols or buffer.dtype != dtype or buffer.shape[0] < rows:
            buffer = torch.empty(max(rows, self.rows), cols, dtype=dtype, device=self.device)
            self._buffers[key] = buffer
        return buffer[:rows]

    def release(self, key: tuple[object, ...]) -> Tensor:
        """Take the whole buffer named ``key`` out of the workspace, contents intact (the next :meth:`take`
        of ``key`` allocates a new one)."""
        return self._buffers.pop(key)

    def put(self, key: tuple[object, ...], buffer: Tensor) -> None:
        """Make ``buffer`` (one :meth:`release` gave, of any workspace) the buffer named ``key``."""
        self._buffers[key] = buffer


ROW_STEP_BITS = 3
"""Low-precision GEMMs run on row counts rounded up to one of ``2**ROW_STEP_BITS`` values per power of two."""

MIN_ROW_STEP = 16
"""The finest row step of :func:`padded_rows` (row counts below 128)."""


def padded_rows(rows: int) -> int:
    """``rows`` rounded up to a multiple of ``2**(floor(log2 rows) - 3)`` (at least :data:`MIN_ROW_STEP`):
    fewer than 12.5 % (or 16) extra rows and at most 8 distinct counts per power of two.

    Why: on the CPU, oneDNN builds a GEMM primitive per operand shape and caches up to 1024 of them (each
    with its scratch memory); the memory's row counts change with every step, so unpadded low-precision
    products fill that cache with shapes met once, and its scratch memory with them (float32 GEMMs do not go
    through it), while padded ones reuse a few hundred."""
    if rows == 0:
        return 0
    step = max(MIN_ROW_STEP, 1 << max(rows.bit_length() - 1 - ROW_STEP_BITS, 0))
    return -(-rows // step) * step


def row_capacity(rows: int) -> int:
    """Rows a workspace needs for steps of up to ``rows`` rows in two padded segments (:func:`padded_rows`
    of the rows with a previous state and of the others)."""
    return rows + (rows >> ROW_STEP_BITS) + 2 * MIN_ROW_STEP
