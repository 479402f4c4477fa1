"""Per-frame mapping on a robot: :class:`OnlineMapper` feeds a trained Trans4Map one frame at a time and
answers the current map at any moment, in memory that does not grow with the frames.

The forward directions of the memory (every direction of a causal memory such as ``gru``) carry their map
states from step to step, so their result after t frames is exactly the offline model's on those t frames.
The backward direction of a bidirectional memory (``bam`` and the other BiGRU rows) reads the frames last to
first, which no online mapper can do for a tour that has not ended: :meth:`OnlineMapper.map` runs it over the
``window`` most recent frames only (their encoded features are kept), from a zero state. That is an
approximation of the offline memory, exact while the window covers every frame so far.
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import torch
from torch import Tensor

from t4m.devices import bf16_supported
from t4m.geometry import check_shape
from t4m.models.memory.base import AllocentricMemory
from t4m.models.memory.rules import Direction, States
from t4m.models.memory.sampling import Entries, ObservedFeatures, read_observed
from t4m.models.memory.scan import scan, zero_states
from t4m.models.trans4map import Trans4Map

__all__ = ["WINDOW", "OnlineMap", "OnlineMapper"]

WINDOW: int = 20
"""Default frames the backward direction of a bidirectional memory reads at :meth:`OnlineMapper.map` (the
paper's sequence length)."""

Precision = Literal["fp32", "bf16"]

STATE_FORMAT: str = "t4m-online-mapper/1"
"""Tag of the files :meth:`OnlineMapper.save` writes."""


class OnlineMap(NamedTuple):
    """The map an :class:`OnlineMapper` holds now.

    Attributes:
        logits: (B, num_classes, Hm, Wm) class scores per cell.
        labels: (B, Hm, Wm) long, the best class of each cell (meaningful where ``observed``).
        observed: (B, Hm, Wm) bool, some frame so far sees the cell.
        world_shift: (B, 3) metres, world [x, y, z] of cell (0, 0).
    """

    logits: Tensor
    labels: Tensor
    observed: Tensor
    world_shift: Tensor


@dataclass
class _Decoded:
    """The last answer of :meth:`OnlineMapper.map`: logits (B, C, Hm, Wm), the (B, Hm, Wm) cells whose
    memory changed since (forward or backward states), and the step."""

    logits: Tensor
    changed: Tensor
    steps: int


@dataclass
class _Backward:
    """The backward directions' states over the kept frames as last computed (per backward direction, its
    states (B * Hm * Wm, H)), and the (B, Hm, Wm) cells whose kept frames changed since (stale states)."""

    states: list[States]
    stale: Tensor


class _Frame(NamedTuple):
    """A frame kept for the backward direction: its features (B, 1, C, h, w), geometry (depth (B, 1, H, W)
    or None, pose (B, 1, 4, 4), intrinsics, the image's (H, W)), its entries on the current map and the
    (B, Hm, Wm) cells they reach (both None after the map grows, until needed)."""

    features: Tensor
    depth: Tensor | None
    pose: Tensor
    intrinsics: Tensor
    image_size: tuple[int, int]
    entries: Entries | None
    seen: Tensor | None


class OnlineMapper:
    """Map one frame at a time with a trained Trans4Map, holding only the memory's map states.

    Args:
        model: a :class:`~t4m.models.trans4map.Trans4Map` (e.g. :func:`t4m.load_model` of a checkpoint);
            put in eval mode. Any projector (max-height or soft) and depth source (sensor or depth head).
        window: frames the backward direction of a bidirectional memory reads at :meth:`map` (>= 1);
            unused by causal memories, which keep no frames.
        precision: ``"fp32"``, or ``"bf16"`` (``torch.autocast`` on the model's device; where the device has
            no native bf16 products, which makes them slower than float32, it maps in float32 and warns).

    :meth:`map` decodes only the part of the map whose memory changed since its last call (with the
    decoder's reach around it), and keeps the rest of its previous answer: the same class scores as
    decoding the whole map. Likewise it runs the backward direction again only for the cells that the
    frames entering and leaving the window since see, the others' backward states being unchanged.

    Call :meth:`reset` before the first :meth:`step`. Inputs may carry a leading batch dimension B
    (several agents mapping at once) or not (one agent, B = 1); outputs always have it.
    """

    def __init__(self, model: Trans4Map, window: int = WINDOW, precision: Precision = "fp32") -> None:
        if not isinstance(model, Trans4Map):
            raise TypeError(f"OnlineMapper wraps a t4m Trans4Map, got {type(model).__name__}")
        if not isinstance(model.memory, AllocentricMemory):
            raise TypeError(
                f"OnlineMapper needs a memory of masked recurrences (an AllocentricMemory), got "
                f"{type(model.memory).__name__}"
            )
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be a positive number of frames, got {window!r}")
        if precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be 'fp32' or 'bf16', got {precision!r}")
        self.model = model.eval()
        self.window = window
        device = next(model.parameters()).device
        if precision == "bf16" and not bf16_supported(device):
            warnings.warn(
                f"{device} has no native bf16 matrix products (slower than float32 there): mapping in fp32",
                stacklevel=2,
            )
            precision = "fp32"
        self.precision = precision
        self._reach = decode_reach(model)
        self._directions: list[Direction] = model.memory.directions()
        self._frames: deque[_Frame] = deque(maxlen=window if self.bidirectional else 0)
        self._states: list[States] | None = None
        self._observed: Tensor | None = None
        self._world_shift: Tensor | None = None
        self._map_size: tuple[int, int] = (0, 0)
        self.steps = 0
        self._decoded: _Decoded | None = None
        self._backward: _Backward | None = None

    @property
    def bidirectional(self) -> bool:
        """Whether the memory has a backward direction (then :meth:`map` reads the kept frames)."""
        return any(d.reverse for d in self._directions)

    @property
    def map_size(self) -> tuple[int, int]:
        """(Hm, Wm) cells of the current map."""
        self._check_started()
        return self._map_size

    @property
    def world_shift(self) -> Tensor:
        """(B, 3) metres, world [x, y, z] of cell (0, 0) of the current map."""
        self._check_started()
        return self._world_shift

    def reset(self, map_size: Sequence[int], world_shift: Tensor) -> None:
        """Start a new map of ``map_size`` (Hm, Wm) cells whose cell (0, 0) is at ``world_shift`` (3,) or
        (B, 3) metres (world [x, y, z], y ignored), forgetting every frame."""
        size = _map_size(map_size)
        shift = _batched(world_shift, None, "world_shift", (3,), "world [x, y, z] of cell (0, 0), metres")
        device = next(self.model.parameters()).device
        shift = shift.to(device=device, dtype=torch.float32)
        rows = shift.shape[0] * size[0] * size[1]
        # states stay float32 under autocast too (the scan keeps them so)
        self._states = zero_states(self._directions, rows, shift.new_empty(()))
        self._observed = torch.zeros(shift.shape[0], *size, dtype=torch.bool, device=device)
        self._world_shift = shift
        self._map_size = size
        self._frames.clear()
        self.steps = 0
        self._decoded = None
        self._backward = None

    def _autocast(self) -> AbstractContextManager:
        device = self._world_shift.device.type
        return torch.autocast(device, dtype=torch.bfloat16) if self.precision == "bf16" else nullcontext()

    @torch.no_grad()
    def step(self, rgb: Tensor, depth: Tensor | None, pose: Tensor, intrinsics: Tensor) -> None:
        """Add one frame: encode it, project it and update the forward states of the cells it sees.

        Args:
            rgb: (3, H, W) or (B, 3, H, W) uint8, or float in [0, 255].
            depth: (H, W) or (B, H, W) z-depth in metres (0 = no depth); None for a model with a depth head.
            pose: (4, 4) or (B, 4, 4) OpenCV camera-to-world matrix (metres).
            intrinsics: (3, 3) or (B, 3, 3) pinhole matrix in pixels.
        """
        self._check_started()
        batch = self._world_shift.shape[0]
        rgb = _batched(rgb, batch, "rgb", (3, "H", "W"), "one RGB frame per agent")[:, None]
        image_size = (int(rgb.shape[-2]), int(rgb.shape[-1]))
        if depth is not None:
            depth = _batched(depth, batch, "depth", image_size, "z-depth in metres, the RGB's size")[:, None]
        pose = _batched(pose, batch, "pose", (4, 4), "camera-to-world matrix, metres")[:, None]
        if intrinsics.ndim not in (2, 3):
            raise ValueError(f"intrinsics must have shape (3, 3) or (B, 3, 3), got {tuple(intrinsics.shape)}")
        with self._autocast():
            frame = _Frame(self.model.encode(rgb, depth), depth, pose, intrinsics, image_size, None, None)
            entries, seen = self._project(frame)
            forward = [k for k, d in enumerate(self._directions) if not d.reverse]
            part = [self._directions[k] for k in forward]
            initial = [self._states[k] for k in forward]
            new = scan(part, read_observed(frame.features, entries), self._rows, initial, in_place=True)
        for k, states in zip(forward, new, strict=True):
            self._states[k] = states
        self._observed |= seen
        self._mark_changed(seen)
        self._frames.append(frame._replace(entries=entries, seen=seen))
        self.steps += 1

    def _mark_changed(self, seen: Tensor) -> None:
        """Mark in the last map and backward states the cells whose memory a new frame seeing ``seen``
        (B, Hm, Wm) changes: a cell's backward state depends only on the kept frames that observe it, so
        those of the new frame and of the one it pushes out of the window (whose cells the map() or memory()
        that made the marks projected)."""
        marks = [self._decoded.changed] if self._decoded is not None else []
        marks += [self._backward.stale] if self._backward is not None else []
        full = self._frames and len(self._frames) == self._frames.maxlen
        for mark in marks:
            mark |= seen
            if full:
                mark |= self._frames[0].seen

    def _all_states(self) -> list[States]:
        """Every direction's states now (a bidirectional memory's backward ones: :meth:`_backward_states`)."""
        states = list(self._states)
        backward = [k for k, d in enumerate(self._directions) if d.reverse]
        if backward and self._frames:  # none kept yet: the backward states are still the zero ones
            for k, new in zip(backward, self._backward_states(), strict=True):
                states[k] = new
        return states

    def _backward_states(self) -> list[States]:
        """The backward directions' states: their recurrences over the kept frames, newest first, from zero
        states; run again only for the cells marked stale since the last call (all of them on the first)."""
        part = [d for d in self._directions if d.reverse]
        cache = self._backward
        if cache is not None and not cache.stale.any():
            return cache.states
        frames = [self._projected_frame(k) for k in range(len(self._frames))]
        read = [read_observed(frame.features, frame.entries) for frame in frames]
        if cache is None:
            new = scan(part, _one_sequence(read), self._rows)
            self._backward = _Backward(new, torch.zeros_like(self._observed))
            return new
        # the stale cells' entries on a map of only those cells (slot s = the s-th stale row), which keeps
        # their order within each frame
        rows = torch.nonzero(cache.stale.view(-1)).squeeze(1)
        slot = torch.full((self._rows,), -1, dtype=torch.long, device=rows.device)
        slot[rows] = torch.arange(rows.numel(), device=rows.device)
        stale_read = []
        for r in read:
            slots = slot[r.cells]
            keep = slots >= 0
            stale_read.append(ObservedFeatures(r.values[keep], slots[keep], [int(keep.sum())]))
        new = scan(part, _one_sequence(stale_read), rows.numel())
        for group, fresh in zip(cache.states, new, strict=True):
            for state, rows_state in zip(group, fresh, strict=True):
                state.index_copy_(0, rows, rows_state)
        cache.stale.zero_()
        return cache.states

    @torch.no_grad()
    def memory(self) -> Tensor:
        """(B, out_channels, Hm, Wm) the memory of the frames so far, before the decoder: the forward
        states, and the backward direction of a bidirectional memory run over the last ``window`` frames from
        a zero state; then the memory's head."""
        self._check_started()
        with self._autocast():
            states = self._all_states()
            return self.model.memory.finish(self._directions, states, self._batch, self._map_size)

    @torch.no_grad()
    def map(self) -> OnlineMap:
        """The map of the frames so far: :meth:`memory`, decoded where it changed since the last call."""
        self._check_started()
        decoded = self._decoded
        if decoded is None or decoded.steps != self.steps:
            with self._autocast():
                states = self._all_states()
                if self._reach is None:
                    memory = self.model.memory.finish(self._directions, states, self._batch, self._map_size)
                    logits = self.model.decoder(memory).float()
                elif decoded is None:  # the unseen map's scores, then the seen cells' box decoded
                    logits = self._blank_logits()
                    self._decode_part(states, self._stateful_cells(), logits)
                else:
                    logits = decoded.logits
                    self._decode_part(states, decoded.changed, logits)
            self._decoded = _Decoded(logits, torch.zeros_like(self._observed), self.steps)
        logits = self._decoded.logits.clone()
        return OnlineMap(logits, logits.argmax(dim=1), self._observed.clone(), self._world_shift.clone())

    def _stateful_cells(self) -> Tensor:
        """(B, Hm, Wm) the cells whose states may not be zero: the observed ones, and those the kept frames
        see on the current map (after :meth:`grow` a kept frame may reach cells the map lacked at its step,
        which the backward direction reads)."""
        cells = self._observed.clone()
        for k in range(len(self._frames)):
            cells |= self._projected_frame(k).seen
        return cells

    def _blank_logits(self) -> Tensor:
        """(B, C, Hm, Wm) class scores of the map before any frame (zero states everywhere), from a decode of
        a small blank map: a cell's scores read the cells within the decoder's reach R, so on a blank map
        they depend only on its distances to the map's edges clipped at R, which the rows and columns of a
        (2R + 1)-cell map take on once each."""
        reach, (height, width) = self._reach, self._map_size
        small = (min(height, 2 * reach + 1), min(width, 2 * reach + 1))
        blank = zero_states(
            self._directions, self._batch * small[0] * small[1], self._world_shift.new_empty(())
        )
        scores = self.model.decoder(self.model.memory.finish(self._directions, blank, self._batch, small))
        rows, cols = _blank_index(height, reach, scores.device), _blank_index(width, reach, scores.device)
        return scores.float()[:, :, rows][:, :, :, cols]

    def _decode_part(self, states: list[States], changed: Tensor, logits: Tensor) -> None:
        """Decode into ``logits`` (B, C, Hm, Wm) the box around the ``changed`` cells (B, Hm, Wm) grown by
        the head's and decoder's reach, from the states of that box grown once more by it (so that the
        convolutions' zero padding at the crop's edges does not reach the cells written)."""
        rows = torch.nonzero(changed.any(dim=0).any(dim=1)).squeeze(1)
        if rows.numel() == 0:
            return
        cols = torch.nonzero(changed.any(dim=0).any(dim=0)).squeeze(1)
        reach, (height, width) = self._reach, self._map_size
        wanted = _grow_box(
            (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1), reach, height, width
        )
        read = _grow_box(wanted, reach, height, width)
        top, bottom, left, right = read
        size = (bottom - top, right - left)
        batch = self._batch

        def crop(state: Tensor) -> Tensor:
            grid = state.view(batch, height, width, state.shape[1])[:, top:bottom, left:right]
            return grid.reshape(-1, state.shape[1])

        cropped = [tuple(crop(s) for s in group) for group in states]
        part = self.model.decoder(self.model.memory.finish(self._directions, cropped, batch, size)).float()
        w_top, w_bottom, w_left, w_right = wanted
        logits[:, :, w_top:w_bottom, w_left:w_right] = part[
            :, :, w_top - top : w_bottom - top, w_left - left : w_right - left
        ]

    def grow(self, map_size: Sequence[int], offset: Sequence[int] = (0, 0)) -> None:
        """Enlarge the map to ``map_size`` (Hm', Wm') cells, the current map's cell (0, 0) landing on cell
        ``offset`` (rows, cols) of the new one: the states are padded with zeros (cells not seen yet) and the
        world shift moves by ``offset`` cells, so every cell seen so far keeps its place in the world."""
        self._check_started()
        size = _map_size(map_size)
        top, left = (int(v) for v in offset)
        old = self._map_size
        if top < 0 or left < 0 or top + old[0] > size[0] or left + old[1] > size[1]:
            raise ValueError(
                f"grow: the current {old} map at offset {(top, left)} must fit inside the new {size} map "
                "(offset >= 0; the map only grows)"
            )
        batch = self._world_shift.shape[0]

        def pad(x: Tensor) -> Tensor:  # (B * Hm * Wm, ...) rows -> the new map's rows
            grid = x.view(batch, *old, *x.shape[1:])
            out = x.new_zeros(batch, *size, *x.shape[1:])
            out[:, top : top + old[0], left : left + old[1]] = grid
            return out.view(batch * size[0] * size[1], *x.shape[1:])

        self._states = [tuple(pad(s) for s in group) for group in self._states]
        self._observed = pad(self._observed.view(-1)).view(batch, *size)
        resolution = self.model.projector.resolution
        self._world_shift = self._world_shift - self._world_shift.new_tensor(
            [left * resolution, 0.0, top * resolution]
        )
        self._map_size = size
        self._frames = deque(
            (f._replace(entries=None, seen=None) for f in self._frames), maxlen=self._frames.maxlen
        )
        self._decoded = None
        self._backward = None

    def state_dict(self) -> dict[str, Any]:
        """Everything :meth:`load_state_dict` needs to go on mapping where this mapper is now (tensors on the
        CPU; the model's weights are not included)."""
        self._check_started()
        return {
            "format": STATE_FORMAT,
            "map_size": list(self._map_size),
            "world_shift": self._world_shift.cpu(),
            "observed": self._observed.cpu(),
            "states": [[s.cpu() for s in group] for group in self._states],
            "steps": self.steps,
            "window": self.window,
            "frames": [
                {
                    "features": f.features.cpu(),
                    "depth": None if f.depth is None else f.depth.cpu(),
                    "pose": f.pose.cpu(),
                    "intrinsics": f.intrinsics.cpu(),
                    "image_size": list(f.image_size),
                }
                for f in self._frames
            ],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` taken from a mapper of the same model (ValueError otherwise)."""
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not an OnlineMapper state (expected format {STATE_FORMAT!r})")
        shapes = [[(d.rule.hidden_size,)] * d.rule.num_states for d in self._directions]
        stored = [[tuple(s.shape[1:]) for s in group] for group in state["states"]]
        if stored != shapes:
            raise ValueError(
                f"the state's memory directions hold states of {stored} channels, this model's memory "
                f"{shapes}: load it into a mapper of the model that wrote it"
            )
        device = next(self.model.parameters()).device
        self._map_size = _map_size(state["map_size"])
        self._world_shift = state["world_shift"].to(device)
        self._observed = state["observed"].to(device)
        self._states = [tuple(s.to(device) for s in group) for group in state["states"]]
        self.steps = int(state["steps"])
        frames = (
            _Frame(
                f["features"].to(device),
                None if f["depth"] is None else f["depth"].to(device),
                f["pose"].to(device),
                f["intrinsics"].to(device),
                tuple(int(v) for v in f["image_size"]),
                None,
                None,
            )
            for f in state["frames"]
        )
        self._frames = deque(frames, maxlen=self._frames.maxlen)
        self._decoded = None
        self._backward = None

    def save(self, path: str | Path) -> None:
        """Write :meth:`state_dict` to ``path`` (``torch.save``)."""
        torch.save(self.state_dict(), Path(path))

    def load(self, path: str | Path) -> None:
        """Go on from the state :meth:`save` wrote to ``path``."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no OnlineMapper state at {path}: write one with OnlineMapper.save")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:  # a truncated or foreign file: torch raises several kinds
            raise ValueError(f"{path} is not a readable OnlineMapper state ({error})") from None
        self.load_state_dict(state)

    def held_bytes(self) -> int:
        """Bytes of the tensors the mapper holds between steps (states, observed cells, kept frames, the last
        map)."""
        self._check_started()
        tensors = [s for group in self._states for s in group] + [self._observed, self._world_shift]
        if self._decoded is not None:
            tensors += [self._decoded.logits, self._decoded.changed]
        if self._backward is not None:
            tensors += [s for group in self._backward.states for s in group] + [self._backward.stale]
        for frame in self._frames:
            kept = (
                frame.features,
                frame.depth,
                frame.pose,
                frame.intrinsics,
                frame.seen,
                *(frame.entries or ()),
            )
            tensors += [t for t in kept if isinstance(t, Tensor)]
        return sum(t.numel() * t.element_size() for t in tensors)

    def _check_started(self) -> None:
        if self._states is None:
            raise RuntimeError("call OnlineMapper.reset(map_size, world_shift) before mapping")

    @property
    def _batch(self) -> int:
        """B, the agents mapped at once."""
        return self._world_shift.shape[0]

    @property
    def _rows(self) -> int:
        """Rows B * Hm * Wm of the map states."""
        return self._batch * self._map_size[0] * self._map_size[1]

    def _project(self, frame: _Frame) -> tuple[Entries, Tensor]:
        """The memory's entries of a frame on the current map, and the (B, Hm, Wm) cells it observes."""
        entries, observed, _ = self.model.entries(
            frame.features,
            frame.depth,
            frame.pose,
            frame.intrinsics,
            self._world_shift,
            frame.image_size,
            self._map_size,
        )
        return entries, observed

    def _projected_frame(self, k: int) -> _Frame:
        """Kept frame k with its entries on the current map (projected again after :meth:`grow`)."""
        frame = self._frames[k]
        if frame.entries is None:
            entries, seen = self._project(frame)
            frame = frame._replace(entries=entries, seen=seen)
            self._frames[k] = frame
        return frame


def _one_sequence(read: Sequence[ObservedFeatures]) -> ObservedFeatures:
    """Frames' observed features (one frame each, oldest first) as one sequence, which a scan of backward
    directions runs newest first."""
    return ObservedFeatures(
        values=torch.cat([r.values for r in read]),
        cells=torch.cat([r.cells for r in read]),
        counts=[count for r in read for count in r.counts],
    )


def _map_size(map_size: Sequence[int]) -> tuple[int, int]:
    size = tuple(int(s) for s in map_size)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"map_size must be (Hm, Wm) positive cells, got {tuple(map_size)}")
    return size


def _batched(x: Tensor, batch: int | None, name: str, shape: Sequence[int | str], hint: str) -> Tensor:
    """``x`` of ``shape`` or (B, *shape) -> (B, *shape), B = ``batch`` (the mapper's agents; None: any)."""
    if isinstance(x, Tensor) and x.ndim == len(shape):
        x = x[None]
    check_shape(x, ("B", *shape), name, hint=hint)
    if batch is not None and x.shape[0] != batch:
        raise ValueError(
            f"{name} has {x.shape[0]} agents (leading B), the map has {batch} (reset's world_shift)"
        )
    return x


def decode_reach(model: Trans4Map) -> int | None:
    """Cells of memory state on each side of a cell that its class scores read (the memory head's reach plus
    the decoder's), or None where the model does not say (then :meth:`OnlineMapper.map` decodes it all)."""
    head = getattr(model.memory, "head_radius", None)
    decoder = getattr(model.decoder, "receptive_radius", None)
    return None if head is None or decoder is None else int(head) + int(decoder)


def _blank_index(size: int, reach: int, device: torch.device) -> Tensor:
    """(size,) long: for each cell along a side of ``size`` cells, the cell of a side of min(size, 2 reach +
    1) cells at the same distances to the edges, clipped at ``reach`` (the middle one for the interior)."""
    if size <= 2 * reach + 1:
        return torch.arange(size, device=device)
    middle = torch.full((size - 2 * reach,), reach, device=device)
    return torch.cat(
        (torch.arange(reach, device=device), middle, torch.arange(reach + 1, 2 * reach + 1, device=device))
    )


def _grow_box(box: tuple[int, int, int, int], by: int, height: int, width: int) -> tuple[int, int, int, int]:
    """(top, bottom, left, right) cells, ends exclusive, grown by ``by`` cells and clipped to the map."""
    top, bottom, left, right = box
    return max(top - by, 0), min(bottom + by, height), max(left - by, 0), min(right + by, width)
