"""DataLoaders over crops that resume mid-epoch and, with ``data.skip_bad``, skip crops that fail to read.

- :class:`EpochSampler`: the epoch's order is drawn from ``seed + epoch`` (as ``DistributedSampler``, one
  shard per process), never from the global random state, and it can start part-way into an epoch.
- :class:`CropLoader`: a DataLoader that follows Lightning's stateful-loader protocol (``state_dict`` /
  ``load_state_dict``, saved in every checkpoint): a run resumed from a mid-epoch checkpoint continues with
  the next batch the interrupted run would have drawn, and reads none of the batches before it. Its
  worker seeds come from its own generator (``seed + epoch``), so loading never consumes the global
  random numbers the model draws.
- :class:`ShardSampler`: validation and test under DDP, each crop on exactly one process (no padding, unlike
  ``DistributedSampler``, which repeats crops to even the shards out and so counts them twice in metrics).
- :class:`SkipUnreadable` + :func:`collate_crops`: a crop that cannot be read becomes an
  :class:`UnreadableCrop` record instead of an error; the loader leaves it out of the batch and lists it
  in :attr:`CropLoader.skipped` (reported each epoch by :class:`t4m.training.callbacks.SkippedCrops`). A
  batch left with no crop is, in one process, ``None`` in training (Lightning skips the step) and left out in
  evaluation; under DDP it is an :class:`EmptyBatch`, whose step every process still takes (see there).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, default_collate

from t4m.data.smnet import DatasetFormatError
from t4m.layout import Batch, Sample
from t4m.ranks import world_and_rank

__all__ = [
    "CropLoader",
    "EmptyBatch",
    "EpochSampler",
    "ShardSampler",
    "SkipUnreadable",
    "UnreadableCrop",
    "collate_crops",
    "run_seed",
]


def run_seed() -> int:
    """The run's seed as ``lightning.seed_everything`` publishes it (``PL_GLOBAL_SEED``), else 0."""
    return int(os.environ.get("PL_GLOBAL_SEED", 0))


class EpochSampler(DistributedSampler):
    """``DistributedSampler`` (order of epoch ``e`` from ``seed + e``; shard ``rank`` of ``num_replicas``)
    that skips the first :attr:`start` indices of its shard on its next pass (then starts from 0 again)."""

    def __init__(
        self, dataset: Dataset, num_replicas: int = 1, rank: int = 0, shuffle: bool = True, seed: int = 0
    ) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed)
        self.start = 0

    def __iter__(self) -> Iterator[int]:
        indices = list(super().__iter__())
        start, self.start = self.start, 0
        return iter(indices[start:])


class ShardSampler(DistributedSampler):
    """Evaluation order: process ``r`` of ``n`` takes crops ``r, r + n, ...`` in order, so every crop is
    evaluated exactly once (shards differ by at most one crop; nothing is repeated to even them out).

    The process group is read when iterating (:func:`t4m.ranks.world_and_rank`), so a loader built before
    the trainer starts it shards correctly. A ``DistributedSampler`` so that Lightning keeps it instead of
    putting its padding one in. For evaluation only: DDP training needs the same number of steps on every
    process (:class:`EpochSampler`).

    Raises:
        ValueError: when iterated with fewer crops than processes (a process without a crop would leave
            the others waiting in the metrics' reduction).
    """

    def __init__(self, dataset: Dataset) -> None:
        super().__init__(dataset, num_replicas=1, rank=0, shuffle=False)

    def _shard(self) -> range:
        world, rank = world_and_rank()
        total = len(self.dataset)  # type: ignore[arg-type]
        if 0 < total < world:
            raise ValueError(
                f"{total} crops to evaluate on {world} processes: every process needs one. Evaluate on at "
                f"most {total} devices (trainer.devices)."
            )
        return range(rank, total, world)

    def __iter__(self) -> Iterator[int]:
        return iter(self._shard())

    def __len__(self) -> int:
        return len(self._shard())


class EmptyBatch:
    """What a DDP loader yields for a batch whose crops were all unreadable (``data.skip_bad``).

    One process cannot skip a step the others take (they would wait for it in the gradient all-reduce, and
    in the buffer broadcast of the first evaluation step), so every process steps: in training with a zero
    loss, whose gradient is zero for every parameter (:func:`t4m.training.tasks.losses.zero_loss`), so the
    others' gradients are averaged with zeros, as for a batch in which no cell is observed; in evaluation
    adding nothing to the metrics. The crops are counted as skipped (:attr:`CropLoader.skipped`).

    Attributes:
        crops: how many unreadable crops the batch had.
    """

    def __init__(self, crops: int) -> None:
        self.crops = crops

    def __repr__(self) -> str:
        return f"EmptyBatch(crops={self.crops})"


@dataclass(frozen=True)
class UnreadableCrop:
    """A crop :class:`SkipUnreadable` could not read: its name and the reader's error message."""

    name: str
    error: str


class SkipUnreadable(Dataset):
    """``dataset[i]``, or an :class:`UnreadableCrop` when reading it raises :class:`DatasetFormatError`
    (a missing, truncated or corrupt file; the message names it).

    Args:
        dataset: a crop dataset with a ``names`` list (:class:`t4m.data.smnet.SMNetCrops`).
    """

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, i: int) -> Sample | UnreadableCrop:
        try:
            return self.dataset[i]
        except DatasetFormatError as err:
            return UnreadableCrop(str(self.dataset.names[i]), str(err))


def collate_crops(samples: Sequence[Sample | UnreadableCrop]) -> tuple[Batch | None, list[UnreadableCrop]]:
    """``(default_collate(readable samples) or None, unreadable crops)``: the :class:`t4m.layout.Batch` of
    the readable samples."""
    bad = [s for s in samples if isinstance(s, UnreadableCrop)]
    good = [s for s in samples if not isinstance(s, UnreadableCrop)]
    return (default_collate(good) if good else None), bad


class CropLoader(DataLoader):
    """A DataLoader whose position within an epoch is saved in checkpoints and that drops unreadable crops.

    Takes DataLoader's arguments; its ``collate_fn`` must return ``(batch, unreadable crops)`` as
    :func:`collate_crops` does (the default here). A batch whose crops were all unreadable is an
    :class:`EmptyBatch` under DDP (every process takes the step); in a single process it is yielded as
    ``None`` in training (``keep_empty``: Lightning skips the step but counts the batch, so epoch ends stay
    where they were) and left out in evaluation.

    Attributes:
        skipped: the unreadable crops met so far (the reporting callback empties it).
        position: batches drawn in the current pass.
    """

    def __init__(self, *args: Any, keep_empty: bool = False, **kwargs: Any) -> None:
        kwargs.setdefault("collate_fn", collate_crops)
        if kwargs.get("generator") is None:
            kwargs["generator"] = torch.Generator()
        super().__init__(*args, **kwargs)
        self.keep_empty = keep_empty
        self.skipped: list[UnreadableCrop] = []
        self.position = 0
        self._resume: tuple[int, int] | None = None

    def _epoch(self) -> int:
        return int(getattr(self.sampler, "epoch", 0))

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        self.position = 0
        if self._resume is not None and isinstance(self.sampler, EpochSampler):
            epoch, batches = self._resume
            if epoch == self._epoch():  # Lightning resumes this epoch (not the next one)
                self.sampler.start = batches * int(self.batch_size or 1)
                self.position = batches
        self._resume = None
        self.generator.manual_seed(run_seed() + self._epoch())
        for batch, bad in super().__iter__():
            self.position += 1
            self.skipped.extend(bad)
            if batch is not None:
                yield batch
            elif world_and_rank()[0] > 1:
                yield EmptyBatch(len(bad))
            elif self.keep_empty:
                yield None

    def state_dict(self) -> dict[str, int]:
        """``{"epoch", "batches"}``: the epoch and how many of its batches were drawn."""
        return {"epoch": self._epoch(), "batches": self.position}

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Start the next pass after ``state["batches"]`` batches if it is epoch ``state["epoch"]``."""
        self._resume = (int(state["epoch"]), int(state["batches"]))
