"""The fast masked recurrence: every step touches only the map cells observed at that step.

For D directions (D = 1 for GRU, 2 for BiGRU), given the observed entries of T frames (sorted by frame,
:class:`~t4m.models.memory.sampling.ObservedFeatures`), step i of direction d reads frame ``t = i``
(forward) or ``t = T - 1 - i`` (backward), gathers the n_t observed rows of its state, computes their
input-side products ``x W_ih^T + b_ih`` and applies its rule (:mod:`t4m.models.memory.cells`: the
hidden-side GEMM (n_t, H) x (H, G) and the gate arithmetic), and writes the rows back in place. Every other
cell keeps its state: the same result as running the cell over the whole map and selecting the observed
cells with ``torch.where``, at ~n_t / (B Hm Wm) of the cost.

The input-side products are computed per step rather than for all K entries at once: at paper size a
(D, K, 3H) product tensor is 1.9 GB, and its per-frame split costs a copy of that size in backward, more
than the GEMM itself (the two directions read different frames at every step, so they share no GEMM).

Gradients come from :class:`_MaskedRecurrence`, a hand-written backward that keeps one full-map gradient
buffer per state and otherwise only the n_t rows of each step (its previous states), recomputing each step
on those rows with autograd. Memory: one (n_t, H) tensor per state and step instead of autograd's gate
activations, and no map-size tensor per step.

With ``checkpoint=True`` (and gradients enabled) the steps run in segments under
``torch.utils.checkpoint``: only the full-map states at segment boundaries are kept, each segment is run
again during backward; peak memory is about (T / s) full-map states plus the rows of one segment of s steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable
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


def default_segment_steps(counts: Sequence[int], num_rows: int) -> int:
    """Steps per checkpoint segment when none is given: the s that minimises the kept memory.

    A segment boundary keeps the full-map states (``num_rows`` rows), a step inside the running segment its
    n_t observed rows, so about ``T / s * num_rows + s * mean(n_t)`` rows are held:
    ``s = sqrt(T * num_rows / mean(n_t))``, between 1 and T (about sqrt(T) when every cell is observed).
    """
    steps = len(counts)
    mean_rows = max(sum(counts) / max(steps, 1), 1.0)
    return max(1, min(steps, round(math.sqrt(steps * num_rows / mean_rows))))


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
        segment_steps: steps per checkpoint segment (default: :func:`default_segment_steps`).

    Returns:
        Each direction's final states, ``num_states`` tensors (num_rows, H); rows never observed keep their
        initial state. The recurrence runs in float32 (float64 for float64 features) whatever the autocast
        setting, so mixed-precision training keeps full-precision memory states.
    """
    dtype = torch.promote_types(observed.values.dtype, torch.float32)
    observed = observed._replace(values=observed.values.to(dtype))
    if initial is None:
        states = zero_states(directions, num_rows, observed.values)
    else:
        states = [tuple(s.to(dtype) for s in group) for group in initial]
    steps = len(observed.counts)
    sizes = [d.rule.num_states for d in directions]

    def run(first: int, last: int, values: Tensor, cells: Tensor, *flat: Tensor) -> tuple[Tensor, ...]:
        new = _run_steps(directions, _regroup(flat, sizes), values, cells, observed.counts, first, last)
        return _flatten(new)

    if not (checkpoint and torch.is_grad_enabled()):
        return _regroup(run(0, steps, observed.values, observed.cells, *_flatten(states)), sizes)
    segment = segment_steps or default_segment_steps(observed.counts, num_rows)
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


class _Plan(NamedTuple):
    """What steps first..last-1 of every direction read: per frame, the entries' map rows and features."""

    directions: Sequence[Direction]
    cells: tuple[Tensor, ...]
    steps: int
    first: int
    last: int
    sizes: tuple[int, ...]

    def order(self) -> list[tuple[int, int]]:
        """(direction, frame) of every non-empty step, in execution order."""
        out = []
        for i in range(self.first, self.last):
            for d, direction in enumerate(self.directions):
                t = self.steps - 1 - i if direction.reverse else i
                if self.cells[t].numel():
                    out.append((d, t))
        return out


def _step(direction: Direction, features: Tensor, previous: States) -> States:
    """New states of n entries: the input-side products ``features W_ih^T + b_ih`` then the rule, in the
    states' dtype (autocast off: a low-precision product would not match the full-precision states)."""
    rule = direction.rule
    with torch.autocast(device_type=features.device.type, enabled=False):
        return rule.step(torch.addmm(rule.input_bias, features, rule.input_weight.t()), previous)


def _advance(
    plan: _Plan, values: Tensor, states: Sequence[States], kept: list[Tensor] | None
) -> list[States]:
    """Run the plan's steps on clones of ``states`` (no autograd); append each step's previous rows to
    ``kept`` when given."""
    states = [tuple(s.clone() for s in group) for group in states]
    pieces = values.split([len(c) for c in plan.cells])
    for d, t in plan.order():
        rows = plan.cells[t]
        previous = tuple(s.index_select(0, rows) for s in states[d])
        if kept is not None:
            kept.extend(previous)
        for state, updated in zip(states[d], _step(plan.directions[d], pieces[t], previous), strict=True):
            state.index_copy_(0, rows, updated)
    return states


class _MaskedRecurrence(torch.autograd.Function):
    """Steps first..last-1 of every direction over full-map states, with a hand-written backward.

    Forward runs without autograd and updates the (cloned) states in place; it keeps only each step's
    previous rows (n_t, H) of the observed cells. Backward walks the steps in reverse with one full-map
    gradient buffer per state, updated in place: the gradient reaching a step's new rows is taken out of
    the buffer (those rows are zeroed, since the step overwrote them), the step is recomputed with autograd
    on its n_t rows alone (the rule's own ``step``, so every rule gets its exact gradient), and the gradient
    of the previous rows is added back. Nothing per step is of map size, unlike autograd through in-place
    ``index_copy_`` (a full-map clone per step) and ``index_select`` (a full-map zero tensor per step).
    """

    @staticmethod
    def forward(ctx, plan: _Plan, values: Tensor, *tensors: Tensor) -> tuple[Tensor, ...]:  # type: ignore[override]
        num_flat = sum(plan.sizes)
        kept: list[Tensor] = []
        states = _advance(plan, values, _regroup(tensors[:num_flat], plan.sizes), kept)
        ctx.plan = plan
        ctx.save_for_backward(
            values, *kept
        )  # saved tensors, so that checkpointing can drop and recompute them
        return _flatten(states)

    @staticmethod
    @once_differentiable
    def backward(ctx, *grads: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        plan: _Plan = ctx.plan
        values, *kept = ctx.saved_tensors
        buffers = _regroup([g.clone() for g in grads], plan.sizes)
        pieces = values.split([len(c) for c in plan.cells])
        grad_pieces: list[Tensor | None] = [None] * len(pieces)
        params = [p for d in plan.directions for p in d.rule.parameters]
        grad_params: dict[int, Tensor] = {}
        order = plan.order()
        offsets = [0]
        for d, _ in order:
            offsets.append(offsets[-1] + plan.sizes[d])
        for k in reversed(range(len(order))):
            d, t = order[k]
            direction, rows = plan.directions[d], plan.cells[t]
            grad_new = tuple(b.index_select(0, rows) for b in buffers[d])
            for b in buffers[d]:
                b.index_fill_(0, rows, 0.0)
            rule_params = direction.rule.parameters
            with torch.enable_grad():
                previous = tuple(s.detach().requires_grad_() for s in kept[offsets[k] : offsets[k + 1]])
                piece = pieces[t].detach().requires_grad_()
                updated = _step(direction, piece, previous)
                wanted = (piece, *previous, *rule_params)
                found = torch.autograd.grad(updated, wanted, grad_new, allow_unused=True)
            grad_piece, grad_previous, grad_rule = (
                found[0],
                found[1 : 1 + len(previous)],
                found[1 + len(previous) :],
            )
            if grad_piece is not None:
                grad_pieces[t] = grad_piece if grad_pieces[t] is None else grad_pieces[t] + grad_piece
            for b, g in zip(buffers[d], grad_previous, strict=True):
                if g is not None:
                    b.index_add_(0, rows, g)
            for p, g in zip(rule_params, grad_rule, strict=True):
                if g is not None:
                    grad_params[id(p)] = g if id(p) not in grad_params else grad_params[id(p)] + g
        grad_values = None
        if ctx.needs_input_grad[1]:
            grad_values = torch.cat(
                [
                    g if g is not None else torch.zeros_like(x)
                    for g, x in zip(grad_pieces, pieces, strict=True)
                ]
            )
        flat = _flatten(buffers)
        return (None, grad_values, *flat, *(grad_params.get(id(p)) for p in params))


def _run_steps(
    directions: Sequence[Direction],
    states: Sequence[States],
    values: Tensor,
    cells: Tensor,
    counts: Sequence[int],
    first: int,
    last: int,
) -> list[States]:
    """Steps first..last-1 of every direction; returns new state tensors (the inputs are not modified)."""
    plan = _Plan(
        directions, tuple(cells.split(list(counts))), len(counts), first, last, tuple(len(g) for g in states)
    )
    params = [p for d in directions for p in d.rule.parameters]
    flat_states = _flatten(states)
    if not torch.is_grad_enabled() or not any(x.requires_grad for x in (values, *flat_states, *params)):
        with torch.no_grad():
            return _advance(plan, values, states, kept=None)
    return _regroup(_MaskedRecurrence.apply(plan, values, *flat_states, *params), plan.sizes)
