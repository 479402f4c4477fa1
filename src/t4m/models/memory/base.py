"""The common shape of every allocentric memory: masked recurrences over the observed cells, then a head."""

from __future__ import annotations

import abc
from typing import NamedTuple

import torch
from torch import Tensor, nn

from t4m.constants import EGO_CHANNELS, HIDDEN_SIZE
from t4m.models.memory.rules import Direction, States
from t4m.models.memory.sampling import Entries, observed_entries, read_observed
from t4m.models.memory.scan import StepRows, scan, step_rows

SAVED_GATES_MIB: float | str = "auto"
"""Default memory for saved gates: ``"auto"``, :data:`AUTO_SAVED_GATES_FRACTION` of the device memory free
when the memory runs on CUDA, none on the CPU (every step's gates recomputed in backward: the lean default
where the model shares the host's memory with everything else)."""

AUTO_SAVED_GATES_FRACTION: float = 0.25
"""Share of the free CUDA memory (the driver's free memory plus PyTorch's cached, unused blocks) that
``saved_gates_mib="auto"`` lets a training forward keep gates in; backward frees them as it uses them."""


def saved_gates_bytes(saved_gates_mib: float | str, device: torch.device) -> int:
    """Bytes the memory on ``device`` may keep gates in: ``saved_gates_mib`` MiB, or for ``"auto"``
    :data:`AUTO_SAVED_GATES_FRACTION` of the free CUDA memory and 0 elsewhere."""
    if saved_gates_mib != "auto":
        return int(float(saved_gates_mib) * 2**20)
    if device.type != "cuda":
        return 0
    free, _ = torch.cuda.mem_get_info(device)
    cached = torch.cuda.memory_reserved(device) - torch.cuda.memory_allocated(device)
    return int(AUTO_SAVED_GATES_FRACTION * (free + cached))


class MemoryPlan(NamedTuple):
    """What a memory needs of the projection alone (:meth:`AllocentricMemory.plan`): the observed entries
    (max-height winners or a soft splat), every direction's step rows and the (Hm, Wm) map they are on."""

    entries: Entries
    rows: StepRows
    map_size: tuple[int, int]

    @property
    def num_rows(self) -> int:
        """Rows B * Hm * Wm of the flattened map states."""
        return self.entries.batch_frames[0] * self.map_size[0] * self.map_size[1]


def check_indices_shape(indices: Tensor, map_size: tuple[int, int]) -> None:
    """Raise ValueError unless ``indices`` (B, T, Hm * Wm) has Hm * Wm cells for ``map_size`` (Hm, Wm)."""
    if indices.ndim != 3 or indices.shape[2] != map_size[0] * map_size[1]:
        raise ValueError(
            f"indices must be (B, T, Hm * Wm) = (B, T, {map_size[0] * map_size[1]}) for map_size "
            f"{tuple(map_size)}, got shape {tuple(indices.shape)}"
        )


def to_map(state: Tensor, batch: int, map_size: tuple[int, int]) -> Tensor:
    """Reshape a (B * Hm * Wm, C) state to a (B, C, Hm, Wm) map (a channels-last view, no copy)."""
    return state.view(batch, map_size[0], map_size[1], state.shape[1]).permute(0, 3, 1, 2)


class AllocentricMemory(nn.Module, abc.ABC):
    """Base class: D masked recurrences (:meth:`directions`) over the observed cells, then :meth:`head`.

    :meth:`accumulate` reads the features of the observed (batch, frame, cell) entries of a projection's
    :meth:`plan` (the max-height winners', ``forward``'s input, or the soft projection's) straight from the
    1/4 feature maps (:func:`~t4m.models.memory.sampling.read_observed`), runs the recurrences
    with the fast scan (:func:`~t4m.models.memory.scan.scan`: zero initial state, only the cells observed
    at step t update at step t), concatenates the directions' final memories (forward first) into
    (B, D * hidden_size, Hm, Wm) and applies the head. Subclasses create the parameters (with the
    published names) and set ``out_channels`` in :meth:`build`, and define :meth:`directions` and
    :meth:`head`; the registered memories take this constructor (the variants of a family differ by class
    attributes), unless they add options of their own.

    Args:
        in_channels: channels C of the egocentric features.
        hidden_size: channels H of each direction's state.
        checkpoint: recompute the recurrence in segments during backward (bounded training memory).
        segment_steps: steps per checkpoint segment (default: the memory-optimal one for the coverage,
            :func:`~t4m.models.memory.scan.default_segment_steps`).
        saved_gates_mib: MiB in which the last steps of a training forward keep their gates for backward,
            which then skips recomputing them (:func:`~t4m.models.memory.scan.scan`; at paper size 64 MiB a
            step); 0 recomputes every step. Ignored with
            ``checkpoint``.
    """

    out_channels: int

    head_radius: int = 0
    """Cells on each side of a cell whose states :meth:`head` reads for it (0: a per-cell head)."""

    def __init__(
        self,
        in_channels: int = EGO_CHANNELS,
        hidden_size: int = HIDDEN_SIZE,
        checkpoint: bool = False,
        segment_steps: int | None = None,
        saved_gates_mib: float | str = SAVED_GATES_MIB,
    ) -> None:
        super().__init__()
        if in_channels < 1 or hidden_size < 1:
            raise ValueError(f"in_channels and hidden_size must be >= 1, got {in_channels}, {hidden_size}")
        if segment_steps is not None and segment_steps < 1:
            raise ValueError(f"segment_steps must be None or >= 1, got {segment_steps}")
        if saved_gates_mib != "auto" and not (
            isinstance(saved_gates_mib, int | float) and saved_gates_mib >= 0
        ):
            raise ValueError(
                f"saved_gates_mib must be 'auto' or MiB >= 0 (0 saves none), got {saved_gates_mib!r}"
            )
        self.in_channels = in_channels
        self.hidden_size = hidden_size
        self.checkpoint = checkpoint
        self.segment_steps = segment_steps
        self.saved_gates_mib = saved_gates_mib
        self.build()

    @abc.abstractmethod
    def build(self) -> None:
        """Create the parameters (published names) from in_channels and hidden_size; set ``out_channels``."""

    @abc.abstractmethod
    def directions(self) -> list[Direction]:
        """The recurrences, in the order their memories are concatenated."""

    def head(self, memory: Tensor) -> Tensor:
        """(B, D * hidden_size, Hm, Wm) concatenated memories -> (B, out_channels, Hm, Wm); identity here."""
        return memory

    def plan(self, entries: Entries, map_size: tuple[int, int]) -> MemoryPlan:
        """The plan of ``entries`` (:func:`~t4m.models.memory.scan.step_rows` of every direction): what
        :meth:`accumulate` needs of the projection alone, found before the frames are encoded where the
        projection allows, so that its waits for values on the host do not wait for the encoder too.

        Args:
            entries: the observed entries, of the max-height winners
                (:class:`~t4m.models.memory.sampling.ObservedEntries`) or of the soft projection
                (:class:`t4m.geometry.SequenceSplat`).
            map_size: (Hm, Wm) in cells.
        """
        map_size = (int(map_size[0]), int(map_size[1]))
        num_rows = entries.batch_frames[0] * map_size[0] * map_size[1]
        rows = step_rows(self.directions(), entries.cells, entries.counts, num_rows)
        return MemoryPlan(entries, rows, map_size)

    def observe(self, indices: Tensor, image_size: tuple[int, int], map_size: tuple[int, int]) -> MemoryPlan:
        """The plan of the max-height winners ``indices`` (B, T, Hm * Wm) of frames of ``image_size`` (H, W)
        (:func:`~t4m.models.memory.sampling.observed_entries`, then :meth:`plan`)."""
        check_indices_shape(indices, map_size)
        return self.plan(observed_entries(indices, image_size), map_size)

    def forward(
        self,
        features: Tensor,
        indices: Tensor | None,
        image_size: tuple[int, int],
        map_size: tuple[int, int],
        plan: MemoryPlan | None = None,
    ) -> Tensor:
        """Accumulate egocentric features into the allocentric memory (:meth:`accumulate` through the
        module's call, so that its hooks run).

        Args:
            features: (B, T, C, h, w) egocentric features.
            indices: (B, T, Hm * Wm) long flat pixel index (v * W + u) of each cell's winning pixel, or -1;
                None with a ``plan`` of another projection (the soft one's).
            image_size: (H, W) of the frames the indices refer to, in pixels.
            map_size: (Hm, Wm) in cells.
            plan: :meth:`plan` of the frames' projection (:meth:`observe` of the same indices), found
                earlier; None finds it here from ``indices``.

        Returns:
            (B, out_channels, Hm, Wm) memory; never-observed cells hold the head of the zero state.
        """
        if indices is not None:
            check_indices_shape(indices, map_size)
        if plan is None:
            if indices is None:
                raise ValueError("pass the winners indices (B, T, Hm * Wm), or the plan of a projection")
            plan = self.observe(indices, image_size, map_size)
        return self.accumulate(features, plan)

    def accumulate(self, features: Tensor, plan: MemoryPlan) -> Tensor:
        """Accumulate egocentric features into the allocentric memory at any projection's entries (the one
        interface of the max-height and the soft projections).

        Args:
            features: (B, T, C, h, w) egocentric features.
            plan: :meth:`plan` (or :meth:`observe`) of the frames' projection onto a (Hm, Wm) map.

        Returns:
            (B, out_channels, Hm, Wm) memory; never-observed cells hold the head of the zero state.
        """
        if features.ndim == 5 and features.shape[2] != self.in_channels:
            raise ValueError(
                f"features must have in_channels = {self.in_channels} channels (B, T, C, h, w), got shape "
                f"{tuple(features.shape)}"
            )
        observed = read_observed(features, plan.entries)
        directions = self.directions()
        states = scan(
            directions,
            observed,
            plan.num_rows,
            checkpoint=self.checkpoint,
            segment_steps=self.segment_steps,
            saved_gates_bytes=saved_gates_bytes(self.saved_gates_mib, features.device),
            rows=plan.rows,
        )
        return self.finish(directions, states, plan.entries.batch_frames[0], plan.map_size)

    def finish(
        self, directions: list[Direction], states: list[States], batch: int, map_size: tuple[int, int]
    ) -> Tensor:
        """Concatenate the directions' memories (forward first) and apply the head -> (B, out, Hm, Wm)."""
        outputs = [d.rule.output(s) for d, s in zip(directions, states, strict=True)]
        both = outputs[0] if len(outputs) == 1 else torch.cat(outputs, dim=1)
        return self.head(to_map(both, batch, map_size))

    def extra_repr(self) -> str:
        return (
            f"in_channels={self.in_channels}, hidden_size={self.hidden_size}, "
            f"out_channels={self.out_channels}, checkpoint={self.checkpoint}"
        )
