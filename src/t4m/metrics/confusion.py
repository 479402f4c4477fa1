"""Confusion-matrix metrics of a semantic map: the paper's Acc, mRecall, mPrecision and mIoU.

Protocol (docs/conventions.md, "Evaluation protocol"): one confusion matrix over the labels, accumulated over
the observed cells only (rows = ground truth, columns = prediction). Acc = trace / total over all labels;
per class IoU = TP / (TP + FP + FN), recall = TP / row sum, precision = TP / column sum, NaN where the
denominator is 0; the means are NaN-ignoring means over every label (void included on Matterport3D).
``exclude_labels`` (Replica: label 5, fireplace) are removed as the published evaluation removes them: their
confusion-matrix rows and columns are zeroed before anything is computed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor
from torchmetrics import Metric

from t4m.constants import CLASS_NAMES, NUM_CLASSES

SUMMARY_KEYS: tuple[str, ...] = ("acc", "mrecall", "mprecision", "miou")
"""Scalar entries of :meth:`MapMetrics.compute`, in the paper's column order."""
PER_CLASS_KEYS: tuple[str, ...] = ("iou", "recall", "precision")
"""Per-class (num_classes,) entries of :meth:`MapMetrics.compute`."""


class MapMetrics(Metric):
    """Acc, mRecall, mPrecision and mIoU of predicted semantic maps over observed cells.

    Args:
        num_classes: number of labels (13: void and the 12 object categories).
        exclude_labels: labels removed from every metric, e.g. ``(FIREPLACE,)`` on Replica: as in the
            published evaluation, their rows and columns of the confusion matrix are zeroed first (cells of
            that ground truth or that prediction count nowhere, ``acc`` included) and their per-class values
            are NaN.
        class_names: one name per label, used by the reports (:mod:`t4m.reporting`).

    State:
        confusion: (num_classes, num_classes) int64 counts of observed cells, rows = ground truth,
            columns = prediction; summed over processes (``dist_reduce_fx="sum"``).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    confusion: Tensor

    def __init__(
        self,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        class_names: Sequence[str] = CLASS_NAMES,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 1:
            raise ValueError(f"num_classes must be a positive int, got {num_classes!r}.")
        bad = [label for label in exclude_labels if not 0 <= int(label) < num_classes]
        if bad:
            raise ValueError(f"exclude_labels {bad} are outside the label range [0, {num_classes - 1}].")
        if len(class_names) != num_classes:
            raise ValueError(
                f"class_names has {len(class_names)} names but num_classes is {num_classes}; "
                "give one name per label."
            )
        self.num_classes = num_classes
        self.exclude_labels = tuple(sorted({int(label) for label in exclude_labels}))
        self.class_names = tuple(class_names)
        self.add_state(
            "confusion", default=torch.zeros(num_classes, num_classes, dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, pred: Tensor, target: Tensor, observed: Tensor) -> None:
        """Add the observed cells of a batch of maps to the confusion matrix.

        Args:
            pred: (B, Hm, Wm) integer predicted labels (e.g. ``logits.argmax(1)``).
            target: (B, Hm, Wm) integer ground-truth labels.
            observed: (B, Hm, Wm) bool, True where some frame saw the cell; only those cells count, and only
                their labels must lie in [0, num_classes).
        """
        self._check_inputs(pred, target, observed)
        pred = pred[observed].long()
        target = target[observed].long()
        for name, labels in (("pred", pred), ("target", target)):
            if labels.numel() and (labels.min() < 0 or labels.max() >= self.num_classes):
                raise ValueError(
                    f"{name} holds labels in [{int(labels.min())}, {int(labels.max())}] on observed cells; "
                    f"they must lie in [0, {self.num_classes - 1}]."
                )
        n = self.num_classes
        counts = torch.bincount(target * n + pred, minlength=n * n)
        self.confusion += counts.reshape(n, n)

    @staticmethod
    def _check_inputs(pred: Tensor, target: Tensor, observed: Tensor) -> None:
        for name, value in (("pred", pred), ("target", target), ("observed", observed)):
            if not isinstance(value, Tensor):
                raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}.")
        for name, value in (("pred", pred), ("target", target)):
            if value.dtype == torch.bool or value.is_floating_point() or value.is_complex():
                raise ValueError(
                    f"{name} must hold integer labels (torch.long), got dtype {value.dtype}; "
                    "take logits.argmax(1) for predictions."
                )
        if observed.dtype != torch.bool:
            raise ValueError(f"observed must be a bool mask, got dtype {observed.dtype}.")
        if pred.ndim != 3:
            raise ValueError(f"pred must have shape (B, Hm, Wm), got {tuple(pred.shape)}.")
        if target.shape != pred.shape or observed.shape != pred.shape:
            raise ValueError(
                "pred, target and observed must share one (B, Hm, Wm) shape, got "
                f"{tuple(pred.shape)}, {tuple(target.shape)} and {tuple(observed.shape)}."
            )

    def compute(self) -> dict[str, Tensor]:
        """Metrics of everything seen so far.

        Returns:
            dict with float64 tensors ``acc``, ``mrecall``, ``mprecision``, ``miou`` (scalars, fractions),
            ``iou``, ``recall``, ``precision`` (num_classes,) with NaN where undefined, and the int64
            ``confusion`` (num_classes, num_classes).
        """
        confusion = self.confusion.double()
        excluded = list(self.exclude_labels)
        if excluded:  # as the published evaluation: the label's ground truth and predictions are dropped
            confusion[excluded, :] = 0
            confusion[:, excluded] = 0
        tp = confusion.diagonal()
        gt_total = confusion.sum(dim=1)
        pred_total = confusion.sum(dim=0)
        total = confusion.sum()
        nan = torch.tensor(math.nan, dtype=torch.float64, device=confusion.device)
        acc = torch.where(total > 0, tp.sum() / total, nan)
        recall = torch.where(gt_total > 0, tp / gt_total, nan)
        precision = torch.where(pred_total > 0, tp / pred_total, nan)
        union = gt_total + pred_total - tp
        iou = torch.where(union > 0, tp / union, nan)
        for values in (recall, precision, iou):
            values[excluded] = nan
        return {
            "acc": acc,
            "mrecall": recall.nanmean(),
            "mprecision": precision.nanmean(),
            "miou": iou.nanmean(),
            "iou": iou,
            "recall": recall,
            "precision": precision,
            "confusion": self.confusion.clone(),
        }


def flatten_metrics(
    results: Mapping[str, Tensor], prefix: str = "", class_names: Sequence[str] = CLASS_NAMES
) -> dict[str, float]:
    """Scalar entries of :meth:`MapMetrics.compute` results for loggers and ``metrics.json``.

    Returns ``{prefix+"acc", prefix+"mrecall", prefix+"mprecision", prefix+"miou"}`` plus
    ``prefix+"iou/<class name>"``, ``prefix+"recall/<class name>"`` and ``prefix+"precision/<class name>"``
    as Python floats (fractions, NaN kept), then any other scalar entry (e.g. :class:`DepthErrors
    <t4m.metrics.depth.DepthErrors>`'); the confusion matrix is left out.
    """
    flat = {prefix + key: float(results[key]) for key in SUMMARY_KEYS if key in results}
    known = {*SUMMARY_KEYS, *PER_CLASS_KEYS}
    others = {
        key: value
        for key, value in results.items()
        if key not in known and isinstance(value, Tensor) and value.ndim == 0
    }
    for key in PER_CLASS_KEYS:
        if key not in results:
            continue
        values = results[key].tolist()
        if len(values) != len(class_names):
            raise ValueError(
                f"results[{key!r}] has {len(values)} classes but {len(class_names)} names were given."
            )
        pairs = zip(class_names, values, strict=True)
        flat.update({f"{prefix}{key}/{name}": float(value) for name, value in pairs})
    flat.update({prefix + key: float(value) for key, value in others.items()})
    return flat
