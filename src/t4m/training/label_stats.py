"""Reference scores that a trained mapper must beat."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from t4m.constants import NUM_CLASSES
from t4m.data.datamodule import CropsDataModule
from t4m.metrics import MapMetrics


def label_histogram(
    datamodule: CropsDataModule, split: str = "train", num_classes: int = NUM_CLASSES
) -> torch.Tensor:
    """(num_classes,) long: how often each label below ``num_classes`` occurs on the observed cells of a
    split's maps."""
    counts = torch.zeros(num_classes, dtype=torch.long)
    for semmap, observed in datamodule.dataset(split).ground_truth():
        counts += torch.bincount(semmap[observed], minlength=num_classes)[:num_classes]
    return counts


def majority_label_results(
    datamodule: CropsDataModule, exclude_labels: Sequence[int] = (), split: str = "val"
) -> dict[str, torch.Tensor]:
    """Metrics of predicting the most frequent training label on every cell of ``split``."""
    label = int(label_histogram(datamodule, "train").argmax())
    # Computed by one process over the whole split: no reduction across DDP processes.
    metrics = MapMetrics(NUM_CLASSES, exclude_labels=exclude_labels, sync_on_compute=False)
    for semmap, observed in datamodule.dataset(split).ground_truth():
        metrics.update(torch.full_like(semmap, label)[None], semmap[None], observed[None])
    results = metrics.compute()
    results["label"] = torch.tensor(label)
    return results
