"""The fast masked recurrence: every step touches only the map cells observed at that step.

For D directions (D = 1 for GRU, 2 for BiGRU), given the observed entries of T frames (sorted by frame,
:class:`~t4m.models.memory.sampling.ObservedFeatures`):

1. the input-side products ``gi = x W_ih^T + b_ih`` of all K entries and all directions come from one
   batched GEMM ((D, K, C) x (D, C, G), the entries shared by the directions);
2. step i of direction d reads frame ``t = i`` (forward) or ``t = T - 1 - i`` (backward), gathers the n_t
   observed rows of its state, applies its rule (:mod:`t4m.models.memory.cells`: only the hidden-side GEMM
   (n_t, H) x (H, G) and the gate arithmetic) and writes the rows back in place (``index_copy_``, whose
   backward keeps only the indices).

Every other cell keeps its state: the same result as running the cell over the whole map and selecting the
observed cells with ``torch.where``, at ~n_t / (B Hm Wm) of the cost and memory.

With ``checkpoint=True`` (and gradients enabled) the steps run in segments under
``torch.utils.checkpoint``: autograd keeps only the full-map states at segment boundaries, the segment is
recomputed during backward; peak memory is about (T / s) full-map states plus one segment of s steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor
from torch.utils.checkpoint import checkpoint as torch_checkpoint

from t4m.models.memory.cells import Rule, States
from t4m.models.memory.sampling import ObservedFeatures


class Direction(NamedTuple):
    """One recurrence of a memory.

    Attributes:
        rule: the update rule (its parameters belong to the memory module).
        reverse: False for t = 0..T-1, True for t = T-1..0.
    """

    rule: Rule
    reverse: bool


def zero_states(directions: Sequence[Direction], num_rows: int, like: Tensor) -> list[States]:
    """Zero initial states: per direction, ``num_states`` tensors (num_rows, hidden_size) like ``like``."""
    return [
        tuple(like.new_zeros(num_rows, d.rule.hidden_size) for _ in range(d.rule.num_states))
        for d in directions
    ]


def default_segment_steps(steps: int) -> int:
    """Steps per checkpoint segment when none is given: ceil(sqrt(T)) balances boundaries and one segment."""
    return max(1, math.ceil(math.sqrt(steps)))


def scan(
    directions: Sequence[Direction],
    observed: ObservedFeatures,
    num_rows: int,
    initial: Sequence[States] | None = None,
    checkpoint: bool = False,
    segment_steps: int | None = None,
) -> list[States]:
    """Run every direction's masked recurrence over the frames of ``observed``.

    Args:
        directions: the recurrences (rules and time directions).
        observed: the observed entries of T frames (values (K, C), map rows (K,), per-frame counts).
        num_rows: rows of the flattened map state, B * Hm * Wm.
        initial: each direction's states (``num_states`` tensors (num_rows, H)); zero when None. Not modified.
        checkpoint: recompute the recurrence in segments during backward (bounded memory).
        segment_steps: steps per checkpoint segment (default ceil(sqrt(T))).

    Returns:
        Each direction's final states, ``num_states`` tensors (num_rows, H); rows never observed keep their
        initial state.
    """
    states = list(initial) if initial is not None else zero_states(directions, num_rows, observed.values)
    steps = len(observed.counts)
    starts = [0]
    for count in observed.counts:
        starts.append(starts[-1] + count)
    sizes = [d.rule.num_states for d in directions]

    def run(first: int, last: int, values: Tensor, cells: Tensor, *flat: Tensor) -> tuple[Tensor, ...]:
        grouped, k = [], 0
        for size in sizes:
            grouped.append(flat[k : k + size])
            k += size
        new = _run_steps(directions, grouped, values, cells, starts, steps, first, last)
        return tuple(s for group in new for s in group)

    if not (checkpoint and torch.is_grad_enabled()):
        return _regroup(run(0, steps, observed.values, observed.cells, *_flatten(states)), sizes)
    segment = segment_steps or default_segment_steps(steps)
    flat = _flatten(states)
    for first in range(0, steps, segment):
        last = min(first + segment, steps)
        flat = torch_checkpoint(run, first, last, observed.values, observed.cells, *flat, use_reentrant=False)
    return _regroup(flat, sizes)


def _flatten(states: Sequence[States]) -> tuple[Tensor, ...]:
    return tuple(s for group in states for s in group)


def _regroup(flat: Sequence[Tensor], sizes: Sequence[int]) -> list[States]:
    out, k = [], 0
    for size in sizes:
        out.append(tuple(flat[k : k + size]))
        k += size
    return out


def _frame_range(direction: Direction, steps: int, first: int, last: int) -> tuple[int, int]:
    """Frames [lo, hi) that steps first..last-1 of a direction read (t = i, or T - 1 - i when reversed)."""
    if direction.reverse:
        return steps - last, steps - first
    return first, last


def _run_steps(
    directions: Sequence[Direction],
    states: Sequence[States],
    values: Tensor,
    cells: Tensor,
    starts: Sequence[int],
    steps: int,
    first: int,
    last: int,
) -> list[States]:
    """Steps first..last-1 of every direction; returns new state tensors (the inputs are not modified)."""
    # entry range [lo, hi) of the frames each direction reads in these steps (frames are contiguous)
    spans = []
    for d in directions:
        lo, hi = _frame_range(d, steps, first, last)
        spans.append((starts[lo], starts[hi]))
    # per-frame pieces via split (its backward concatenates the pieces' gradients once; slicing each
    # piece would materialise a full-size zero gradient per step)
    counts = [starts[t + 1] - starts[t] for t in range(steps)]
    pieces = []
    for d, gi_all in enumerate(_input_products(directions, values, spans)):
        lo, hi = _frame_range(directions[d], steps, first, last)
        pieces.append(dict(zip(range(lo, hi), gi_all.split(counts[lo:hi]), strict=True)))
    new_states = [tuple(s.clone() for s in group) for group in states]
    for i in range(first, last):
        for d, direction in enumerate(directions):
            t = steps - 1 - i if direction.reverse else i
            lo, hi = starts[t], starts[t + 1]
            if hi == lo:
                continue
            rows = cells[lo:hi]
            gi = pieces[d][t]
            previous = tuple(s.index_select(0, rows) for s in new_states[d])
            for state, updated in zip(new_states[d], direction.rule.step(gi, previous), strict=True):
                state.index_copy_(0, rows, updated)
    return new_states


def _input_products(
    directions: Sequence[Direction], values: Tensor, spans: Sequence[tuple[int, int]]
) -> list[Tensor]:
    """``values[lo:hi] W_ih^T + b_ih`` per direction, (n, G) each.

    When the directions read the same entries (whole-sequence runs), one batched GEMM ``baddbmm`` computes
    all of them into a (D, n, G) tensor whose per-direction slices are contiguous, so the per-frame splits
    and their backward (a concatenation along dim 0) stay cheap. (Concatenating the weights into one
    (n, D * G) product instead would make the backward concatenate strided column blocks, which costs more
    than the GEMM itself at map size.)
    """
    if len(directions) > 1 and all(span == spans[0] for span in spans):
        lo, hi = spans[0]
        weight = torch.stack([d.rule.input_weight for d in directions])  # (D, G, C)
        bias = torch.stack([d.rule.input_bias for d in directions]).unsqueeze(1)  # (D, 1, G)
        x = values[lo:hi]
        return list(
            torch.baddbmm(bias, x.expand(len(directions), *x.shape), weight.transpose(1, 2)).unbind(0)
        )
    return [
        torch.addmm(d.rule.input_bias, values[lo:hi], d.rule.input_weight.t())
        for d, (lo, hi) in zip(directions, spans, strict=True)
    ]
