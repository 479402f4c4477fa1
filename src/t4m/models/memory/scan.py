"""The fast masked recurrence: every step touches only the map cells observed at that step.

For D directions (D = 1 for GRU, 2 for BiGRU), given the observed entries of T frames (sorted by frame,
:class:`~t4m.models.memory.sampling.ObservedFeatures`), step i of direction d reads frame ``t = i``
(forward) or ``t = T - 1 - i`` (backward), gathers the n_t observed rows of its state, applies its rule's
kernel (:class:`~t4m.models.memory.rules.KernelRule`, e.g. :mod:`t4m.models.memory.gru_kernel`: the input-
and hidden-side GEMMs of the n_t rows and the gate arithmetic) and writes the rows back in place. Every
other cell keeps its state: the same result as running the cell over the whole map and selecting the
observed cells with ``torch.where``, at ~n_t / (B Hm Wm) of the cost.

The input-side products are computed per step rather than for all K entries at once: at paper size a
(D, K, 3H) product tensor is 1.9 GB (the two directions read different frames at every step, so they share
no GEMM).

From a zero initial state, the rows a direction observes for the first time still hold zero: a step puts
them last and its kernel skips their hidden-side products (``rule.skips_zero_states``,
:mod:`t4m.models.memory.kernel`) and keeps no previous rows for them. Every cell a direction observes is
first observed once, so the saving is the distinct observed cells' share of all observations (a fifth for
20 frames that each see a random quarter of the map).

A rule without a hand-written kernel (not a :class:`~t4m.models.memory.rules.KernelRule`: the ``cell``
memory's) runs the same steps through :func:`~t4m.models.memory.autograd.autograd_steps`, which autograd
differentiates; ``autograd=True`` runs every rule so (the reference of the kernels). Checkpointing applies
to both, saved gates to the kernels only.

The kernels' gradients come from :class:`_MaskedRecurrence`, a hand-written backward that keeps one
full-map gradient buffer per state and otherwise only the n_t rows of each step (its previous states); each
step's gates are recomputed from those rows by the kernel, which also writes out their gradients. Memory:
one (n_t, H) tensor per state and step instead of autograd's gate activations, and no map-size tensor per
step.

Within ``saved_gates_bytes`` the last steps of the forward keep their gates instead (``kernel.save()``:
(n_t, 4H) per GRU layer, four times a step's previous rows): they are the first steps of the backward,
which reads them instead of recomputing them, the same values to the bit. Recomputing a GRU step's gates
repeats both of its gate GEMMs, so saved gates trade memory for backward time (at paper size, 15 600 rows,
a step's gates take 64 MB).

Mixed precision: under ``torch.autocast`` (Lightning's ``bf16-mixed`` / ``16-mixed``) the matrix products
run in the autocast dtype (float32 accumulation inside the GEMMs), while the map states, the gates'
nonlinearities, the state updates and the parameters' gradients stay in float32.

With ``checkpoint=True`` (and gradients enabled) the steps run in segments under
``torch.utils.checkpoint``: only the full-map states at segment boundaries are kept, each segment is run
again during backward; peak memory is about (T / s) full-map states plus the rows of one segment of s steps
(and no gates are saved).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable
from torch.utils.checkpoint import checkpoint as torch_checkpoint

from t4m.devices import bf16_supported
from t4m.models.memory.autograd import autograd_steps
from t4m.models.memory.kernel import with_ones
from t4m.models.memory.rules import Direction, Kernel, KernelRule, States
from t4m.models.memory.sampling import ObservedFeatures
from t4m.models.memory.workspace import Workspace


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
    products: torch.dtype | None = None,
    saved_gates_bytes: int = 0,
    rows: StepRows | None = None,
    autograd: bool = False,
    in_place: bool = False,
) -> list[States]:
    """Run every direction's masked recurrence over the frames of ``observed``.

    Directions whose rule is a :class:`~t4m.models.memory.rules.KernelRule` run its hand-written kernel,
    the others :func:`~t4m.models.memory.autograd.autograd_steps`.

    Args:
        directions: the recurrences (rules and time directions).
        observed: the observed entries of T frames (values (K, C), map rows (K,), per-frame counts).
        num_rows: rows of the flattened map state, B * Hm * Wm.
        initial: each direction's states (``num_states`` tensors (num_rows, H)); zero when None. Not modified.
        checkpoint: recompute the recurrence in segments during backward (bounded memory).
        segment_steps: steps per checkpoint segment (default: :func:`default_segment_steps`).
        products: dtype of the matrix products (default: :func:`product_dtype`, the autocast dtype under
            autocast, else the states' dtype).
        saved_gates_bytes: memory the last forward steps may keep their gates in for backward (which then
            skips recomputing them); 0 recomputes every step's. Ignored with ``checkpoint``.
        rows: :func:`step_rows` of the same directions and entries, found beforehand (from zero states
            only); None finds them here.
        autograd: run every direction through autograd, kernels or not (the reference of the kernels).
        in_place: update the ``initial`` states themselves instead of copies (without gradients; an online
            mapper's states, which nothing else reads, spared a full-map copy per frame).

    Returns:
        Each direction's final states, ``num_states`` tensors (num_rows, H); rows never observed keep their
        initial state. The states are float32 (float64 for float64 features).
    """
    if rows is not None and initial is not None:
        raise ValueError("scan: precomputed step rows are those of a scan from zero states (initial=None)")
    if in_place and (initial is None or torch.is_grad_enabled()):
        raise ValueError("scan: in_place updates given initial states, with gradients off (torch.no_grad)")
    state_dtype = torch.promote_types(observed.values.dtype, torch.float32)
    products = products or product_dtype(observed.values.device, state_dtype)
    fast = [isinstance(d.rule, KernelRule) and not autograd for d in directions]
    kernel_values = with_ones(observed.values.to(products)) if any(fast) else None  # (K, C + 1)
    plain_values = observed.values.to(state_dtype) if not all(fast) else None  # (K, C)
    if initial is None:
        states = zero_states(directions, num_rows, observed.values.new_empty((), dtype=state_dtype))
    else:
        states = [tuple(s.to(state_dtype) for s in group) for group in initial]
    steps = len(observed.counts)
    sizes = [d.rule.num_states for d in directions]

    def run(
        first: int, last: int, kernel_values: Tensor | None, plain_values: Tensor | None, cells: Tensor,
        *flat: Tensor,
    ) -> tuple[Tensor, ...]:  # fmt: skip
        new = _run_steps(
            directions,
            fast,
            _regroup(flat, sizes),
            (kernel_values, plain_values),
            cells,
            observed.counts,
            (first, last),
            products,
            zero_initial=initial is None,
            saved_gates_bytes=0 if checkpoint else saved_gates_bytes,
            rows=rows,
            in_place=in_place,
        )
        return _flatten(new)

    if not (checkpoint and torch.is_grad_enabled()):
        return _regroup(run(0, steps, kernel_values, plain_values, observed.cells, *_flatten(states)), sizes)
    segment = segment_steps or default_segment_steps(observed.counts, num_rows)
    flat = _flatten(states)
    for first in range(0, steps, segment):
        last = min(first + segment, steps)
        flat = torch_checkpoint(
            run, first, last, kernel_values, plain_values, observed.cells, *flat, use_reentrant=False
        )
    return _regroup(flat, sizes)


def product_dtype(device: torch.device, state_dtype: torch.dtype) -> torch.dtype:
    """dtype of the recurrence's matrix products: the autocast dtype of ``device`` when autocast is on there
    and the states are float32, else the states' dtype; float32 (with a warning, once) for bf16 autocast on
    a device that would only emulate bf16 (:func:`t4m.devices.bf16_supported`)."""
    if state_dtype != torch.float32 or not torch.is_autocast_enabled(device.type):
        return state_dtype
    dtype = torch.get_autocast_dtype(device.type)
    if dtype == torch.bfloat16 and not bf16_supported(device):
        warnings.warn(
            f"bf16 autocast on a {device.type} device without native bfloat16: the memory's matrix products "
            "run in float32 (emulated bf16 would be slower)",
            stacklevel=2,
        )
        return state_dtype
    return dtype


def _flatten(states: Sequence[States]) -> tuple[Tensor, ...]:
    return tuple(s for group in states for s in group)


def _regroup(flat: Sequence[Tensor], sizes: Sequence[int]) -> list[States]:
    out, k = [], 0
    for size in sizes:
        out.append(tuple(flat[k : k + size]))
        k += size
    return out


class _StepRows(NamedTuple):
    """The map rows one step of one direction updates, in the order its kernel takes them.

    Attributes:
        rows: (n,) map rows; those with a previous state first.
        kept: m, how many rows' previous states are read (the others hold the zero initial state).
        take: (n,) positions of ``rows`` among the frame's entries; None when in the frame's own order.
        back: (n,) the inverse permutation of ``take`` (where each entry went); None with ``take``.
    """

    rows: Tensor
    kept: int
    take: Tensor | None
    back: Tensor | None


def _step_rows(
    directions: Sequence[Direction], cells: Sequence[Tensor], num_rows: int, zero_initial: bool
) -> tuple[tuple[_StepRows, ...], ...]:
    """Per direction and frame, the rows of its step: from a zero initial state, with a rule that
    ``skips_zero_states``, the rows the direction has not observed before last; else the frame's order."""
    out = []
    for direction in directions:
        if not (cells and zero_initial and direction.rule.skips_zero_states):
            out.append(tuple(_StepRows(c, len(c), None, None) for c in cells))
            continue
        seen = torch.zeros(num_rows, dtype=torch.bool, device=cells[0].device)
        fresh = [None] * len(cells)
        for t in reversed(range(len(cells))) if direction.reverse else range(len(cells)):
            fresh[t] = ~seen[cells[t]]
            seen[cells[t]] = True
        counts = torch.stack([f.sum() for f in fresh]).tolist()
        steps = []
        for c, f, count in zip(cells, fresh, counts, strict=True):
            if count == 0:
                steps.append(_StepRows(c, len(c), None, None))
                continue
            take = torch.argsort(f.to(torch.uint8), stable=True)  # rows seen before, then the new ones
            steps.append(_StepRows(c[take], len(c) - count, take, torch.argsort(take)))
        out.append(tuple(steps))
    return tuple(out)


StepRows = tuple[tuple[_StepRows, ...], ...]
"""Per direction and frame, the rows of its step (:func:`step_rows`)."""


def step_rows(
    directions: Sequence[Direction], cells: Tensor, counts: Sequence[int], num_rows: int
) -> StepRows:
    """The rows every step of a scan from zero states updates, for entries with map rows ``cells`` (K,)
    and per-frame ``counts``: they depend on the rows alone (and wait for their values on the host once
    per direction), so they can be found before the features are (:func:`scan`'s ``rows``)."""
    return _step_rows(directions, tuple(cells.split(list(counts))), num_rows, zero_initial=True)


class _Plan(NamedTuple):
    """What steps first..last-1 of every direction read: per frame, the entries' map rows and each
    direction's order of them; the dtypes."""

    directions: Sequence[Direction]
    cells: tuple[Tensor, ...]
    step_rows: tuple[tuple[_StepRows, ...], ...]
    steps: int
    first: int
    last: int
    sizes: tuple[int, ...]
    product_dtype: torch.dtype
    state_dtype: torch.dtype
    saved_gates_bytes: int

    def order(self) -> list[tuple[int, int]]:
        """(direction, frame) of every non-empty step, in execution order."""
        out = []
        for i in range(self.first, self.last):
            for d, direction in enumerate(self.directions):
                t = self.steps - 1 - i if direction.reverse else i
                if self.cells[t].numel():
                    out.append((d, t))
        return out

    def workspace(self, device: torch.device) -> Workspace:
        """Scratch buffers for the plan's steps (the largest frame's rows). Low-precision products on the CPU
        run on padded row counts (oneDNN keeps state per GEMM shape; CUDA's GEMMs keep none)."""
        rows = max((len(c) for c in self.cells), default=0)
        pad_rows = self.product_dtype != self.state_dtype and device.type == "cpu"
        return Workspace(rows, device, pad_rows)

    def kernels(self, ws: Workspace) -> list[Kernel]:
        """Every direction's rule bound to the plan's dtypes; they share ``ws`` (the steps run one by one)."""
        return [d.rule.bind(self.product_dtype, self.state_dtype, ws) for d in self.directions]

    def saved_steps(self, order: Sequence[tuple[int, int]], kernels: Sequence[Kernel], ws: Workspace) -> int:
        """How many of the last steps of ``order`` (:meth:`order`'s) save their gates (``kernel.save()``:
        whole workspace buffers of ``ws.rows`` rows) within :attr:`saved_gates_bytes`."""
        budget, count = self.saved_gates_bytes, 0
        for d, _ in reversed(order):
            cost = ws.rows * kernels[d].saved_columns() * self.state_dtype.itemsize
            if cost == 0 or cost > budget:
                break
            budget -= cost
            count += 1
        return count

    def kept_rows(self) -> list[int]:
        """Per direction, the previous rows its steps read in total (each step keeps them)."""
        total = [0] * len(self.directions)
        for d, t in self.order():
            total[d] += self.step_rows[d][t].kept
        return total

    def features(self, pieces: Sequence[Tensor], ws: Workspace, d: int, t: int) -> Tensor:
        """The features ``[x | 1]`` of direction d's step at frame t, in its rows' order."""
        return _reorder(pieces[t], self.step_rows[d][t].take, ws, "x")

    def frame_order(self, grad: Tensor, ws: Workspace, d: int, t: int) -> Tensor:
        """A gradient of direction d's step at frame t in the frame's order of its entries (a gather by the
        inverse permutation: on the CPU faster than scattering with ``index_add_``, above all in bf16)."""
        return _reorder(grad, self.step_rows[d][t].back, ws, "grad_x")


def _reorder(x: Tensor, order: Tensor | None, ws: Workspace, name: str) -> Tensor:
    """``x[order]`` in the workspace matrix ``name``; ``x`` itself when ``order`` is None."""
    if order is None:
        return x
    return torch.index_select(x, 0, order, out=ws.take((name,), len(order), x.shape[1], x.dtype))


def _advance(
    plan: _Plan, values: Tensor, states: Sequence[States], keep: bool, in_place: bool = False
) -> tuple[list[States], list[Tensor], list[tuple[Tensor, ...]]]:
    """Run the plan's steps on clones of ``states`` (on ``states`` themselves ``in_place``; no autograd);
    with ``keep``, also return the previous rows of every step, stacked in step order (one (rows, H) tensor
    per direction and state), and the saved gates of the last :meth:`_Plan.saved_steps` steps
    (``kernel.save()`` of each, in step order)."""
    states = [tuple(group) if in_place else tuple(s.clone() for s in group) for group in states]
    pieces = values.split([len(c) for c in plan.cells])
    ws = plan.workspace(values.device)
    kernels = plan.kernels(ws)
    kept = [
        [s.new_empty(rows, s.shape[1]) for s in group] if keep else []
        for group, rows in zip(states, plan.kept_rows(), strict=True)
    ]
    offsets = [0] * len(states)
    order = plan.order()
    first_saved = len(order) - plan.saved_steps(order, kernels, ws) if keep else len(order)
    saved = []
    with torch.autocast(device_type=values.device.type, enabled=False):
        for i, (d, t) in enumerate(order):
            rows, m = plan.step_rows[d][t][:2]
            previous = tuple(
                torch.index_select(s, 0, rows[:m], out=_rows_buffer(kept, ws, d, j, offsets[d], m, s))
                for j, s in enumerate(states[d])
            )
            offsets[d] += m
            updates = kernels[d].forward(plan.features(pieces, ws, d, t), previous)
            for state, updated in zip(states[d], updates, strict=True):
                state.index_copy_(0, rows, updated)
            if i >= first_saved:
                saved.append(kernels[d].save())
    return states, [k for group in kept for k in group], saved


def _rows_buffer(
    kept: list[list[Tensor]], ws: Workspace, d: int, j: int, start: int, n: int, state: Tensor
) -> Tensor:
    """Where step rows start..start+n of direction d's state j go: the kept rows, or scratch."""
    if kept[d]:
        return kept[d][j][start : start + n]
    return ws.take(("previous", j), n, state.shape[1], state.dtype)


class _MaskedRecurrence(torch.autograd.Function):
    """Steps first..last-1 of every direction over full-map states, with a hand-written backward.

    Forward runs without autograd and updates the (cloned) states in place; it keeps only each step's
    previous rows (n_t, H) of the observed cells. Backward walks the steps in reverse with one full-map
    gradient buffer per state, updated in place: the gradient reaching a step's new rows is read out of
    the buffer, the rule's kernel recomputes the step's gates from its n_t rows (or reads the ones the
    forward saved) and returns the gradients
    of the rows' features and previous states (written over those rows of the buffer: the step overwrote
    the rows, so nothing else reaches their previous values) and of the parameters (summed over the steps).
    Nothing per step is of map size, unlike autograd through in-place ``index_copy_`` (a full-map clone per
    step) and ``index_select`` (a full-map zero tensor per step).
    """

    @staticmethod
    def forward(ctx, plan: _Plan, values: Tensor, *tensors: Tensor) -> tuple[Tensor, ...]:  # type: ignore[override]
        num_flat = sum(plan.sizes)
        states, kept, saved = _advance(plan, values, _regroup(tensors[:num_flat], plan.sizes), keep=True)
        ctx.plan = plan
        ctx.saved_gates = saved  # the forward's scratch, not saved tensors: backward frees them as it goes
        ctx.save_for_backward(values, *kept)  # saved tensors: checkpointing can drop and recompute them
        return _flatten(states)

    @staticmethod
    @once_differentiable
    def backward(ctx, *grads: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        plan: _Plan = ctx.plan
        values, *kept_flat = ctx.saved_tensors
        kept = _regroup(kept_flat, plan.sizes)
        saved, ctx.saved_gates = ctx.saved_gates, []  # used up: a retained graph's next backward recomputes
        order = plan.order()
        first_saved = len(order) - len(saved)  # the last len(saved) steps saved their gates
        buffers = _regroup([g.clone() for g in grads], plan.sizes)
        pieces = values.split([len(c) for c in plan.cells])
        need_values = ctx.needs_input_grad[1]
        grad_values = torch.zeros_like(values) if need_values else None
        grad_pieces = grad_values.split([len(c) for c in plan.cells]) if need_values else None
        ws = plan.workspace(values.device)
        kernels = plan.kernels(ws)
        offsets = plan.kept_rows()
        with torch.autocast(device_type=values.device.type, enabled=False):
            for i in reversed(range(len(order))):
                d, t = order[i]
                rows, m = plan.step_rows[d][t][:2]
                offsets[d] -= m
                previous = tuple(k[offsets[d] : offsets[d] + m] for k in kept[d])
                grad_new = tuple(
                    torch.index_select(b, 0, rows, out=ws.take(("grad", j), len(rows), b.shape[1], b.dtype))
                    for j, b in enumerate(buffers[d])
                )
                x = plan.features(pieces, ws, d, t)
                recompute = i < first_saved
                if not recompute:
                    kernels[d].restore_saved(saved.pop())  # the workspace's buffers from now on
                grad_x, grad_previous = kernels[d].backward(x, previous, grad_new, need_values, recompute)
                if grad_x is not None:
                    grad_pieces[t].add_(plan.frame_order(grad_x, ws, d, t))
                for b, g in zip(buffers[d], grad_previous, strict=True):  # the step's rows are unique
                    if g is None:  # the step overwrote the state
                        b.index_fill_(0, rows, 0.0)
                        continue
                    b.index_copy_(0, rows[:m], g)
                    b.index_fill_(0, rows[m:], 0.0)  # rows of the zero initial state: nothing to pass on
        grad_params = [g for kernel in kernels for g in kernel.parameter_grads()]
        return (None, grad_values, *_flatten(buffers), *grad_params)


def _run_steps(
    directions: Sequence[Direction],
    fast: Sequence[bool],
    states: Sequence[States],
    values: tuple[Tensor | None, Tensor | None],
    cells: Tensor,
    counts: Sequence[int],
    span: tuple[int, int],
    product_dtype: torch.dtype,
    zero_initial: bool,
    saved_gates_bytes: int,
    rows: StepRows | None = None,
    in_place: bool = False,
) -> list[States]:
    """Steps first..last-1 (``span``) of every direction; returns new state tensors (the inputs are not
    modified unless ``in_place``). The ``fast`` directions run their kernels on ``values[0]``, the features
    ``[x | 1]`` in the products' dtype; the others autograd on ``values[1]``, the features (K, C).
    ``zero_initial``: the scan started from zero states (rows not observed yet still hold them);
    ``saved_gates_bytes``, ``rows``: :func:`scan`'s."""
    new: list[States] = [()] * len(directions)
    for kernels in (True, False):  # the kernels' directions, then autograd's
        ids = [d for d, f in enumerate(fast) if f == kernels]
        if not ids:
            continue
        picked = ([directions[d] for d in ids], [states[d] for d in ids], values[0 if kernels else 1])
        shared = (*picked, cells, counts, span, product_dtype)
        if kernels:
            own_rows = None if rows is None else tuple(rows[d] for d in ids)
            part = _kernel_steps(*shared, zero_initial, saved_gates_bytes, own_rows, in_place)
        else:
            part = autograd_steps(*shared, in_place)
        for d, group in zip(ids, part, strict=True):
            new[d] = group
    return new


def _kernel_steps(
    directions: Sequence[Direction],
    states: Sequence[States],
    values: Tensor,
    cells: Tensor,
    counts: Sequence[int],
    span: tuple[int, int],
    product_dtype: torch.dtype,
    zero_initial: bool,
    saved_gates_bytes: int,
    rows: StepRows | None,
    in_place: bool = False,
) -> list[States]:
    """:func:`_run_steps` of directions whose rules all have kernels, through :class:`_MaskedRecurrence`."""
    per_frame = tuple(cells.split(list(counts)))
    plan = _Plan(
        directions,
        per_frame,
        rows if rows is not None else _step_rows(directions, per_frame, states[0][0].shape[0], zero_initial),
        len(counts),
        *span,
        tuple(len(g) for g in states),
        product_dtype,
        states[0][0].dtype,
        saved_gates_bytes,
    )
    params = [p for d in directions for p in d.rule.parameters]
    flat_states = _flatten(states)
    if not torch.is_grad_enabled() or not any(x.requires_grad for x in (values, *flat_states, *params)):
        with torch.no_grad():
            return _advance(plan, values, states, keep=False, in_place=in_place)[0]
    return _regroup(_MaskedRecurrence.apply(plan, values, *flat_states, *params), plan.sizes)
