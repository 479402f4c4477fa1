"""The masked recurrence with plain autograd: any rule's step on the rows observed at each step.

The engine of rules without a hand-written kernel (the ``cell`` memory, :mod:`t4m.models.memory.cell`) and
the formulation the kernels are tested against (``scan(..., autograd=True)``,
:func:`t4m.models.memory.scan.scan`). Step i of a direction reads frame t (t = i forward, T - 1 - i
backward), gathers the previous states of the n_t map rows observed in it, calls ``rule.step`` (the rule's
modules, recorded by autograd) and writes the new rows back into the full-map states. Autograd keeps per
step what the rule's modules save of their n_t rows, and the rows' indices: ``index_select`` and
``index_copy_`` save no map-size tensor.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from t4m.models.memory.rules import Direction, States


def autograd_steps(
    directions: Sequence[Direction],
    states: Sequence[States],
    values: Tensor,
    cells: Tensor,
    counts: Sequence[int],
    span: tuple[int, int],
    products: torch.dtype,
    in_place: bool = False,
) -> list[States]:
    """Steps first..last-1 (``span``) of every direction, recorded by autograd.

    Args:
        directions: the recurrences (rules and time directions).
        states: each direction's states, ``num_states`` tensors (num_rows, H); not modified unless
            ``in_place`` (updated themselves, without gradients).
        values: (K, C) features of the observed entries, sorted by frame.
        cells: (K,) long map rows of the entries.
        counts: T ints, entries per frame.
        span: (first, last) steps to run.
        products: dtype of the matrix products: the modules run under autocast to it when it differs from the
            states' dtype, else with autocast off.
        in_place: see ``states``.

    Returns:
        Each direction's new states, (num_rows, H) tensors in the states' dtype. A direction with no observed
        row in ``span`` adds zero times its parameters and features, so that each of them gets a gradient
        (DDP expects one for each parameter in every step).
    """
    first, last = span
    steps = len(counts)
    pieces, rows = values.split(list(counts)), cells.split(list(counts))
    low = products != states[0][0].dtype if states else False
    out = []
    with torch.autocast(device_type=values.device.type, dtype=products, enabled=low):
        for (rule, reverse), group in zip(directions, states, strict=True):
            new = list(group) if in_place else [s.clone() for s in group]
            ran = False
            for i in range(first, last):
                t = steps - 1 - i if reverse else i
                if rows[t].numel() == 0:
                    continue
                updated = rule.step(pieces[t], [s.index_select(0, rows[t]) for s in new])
                for state, update in zip(new, updated, strict=True):
                    state.index_copy_(0, rows[t], update.to(state.dtype))
                ran = True
            if not ran and torch.is_grad_enabled():
                new[0] = new[0] + sum((p.sum() for p in rule.parameters), values.sum()) * 0.0
            out.append(tuple(new))
    return out
