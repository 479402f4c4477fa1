"""Boundary F1 (mBF1) of semantic maps, the paper's boundary metric (docs/conventions.md).

Protocol: unobserved cells are set to void in both maps. For each class ``c`` in 1..12, the boundary points
of ``pred == c`` and of ``target == c`` are the points of every contour OpenCV's ``findContours`` returns
(``RETR_LIST``, ``CHAIN_APPROX_NONE``), concatenated as a list: a point that several contours (or one contour
twice, as along a one-cell-wide line) pass through counts each time, as in the published code. A predicted
point is a hit when some ground-truth point lies at squared distance ``< tolerance ** 2`` cells, and a
ground-truth point is a hit when some predicted point does. Hits and point counts are summed over all maps
(scenes) first; then precision = predicted hits / predicted points, recall = ground-truth hits / ground-truth
points, BF1 = 2 P R / (P + R) per class and mBF1 = the NaN-ignoring mean over classes 1..12 minus
``exclude_labels`` (Replica excludes 5, fireplace).

Undefined values: precision is NaN for a class with no predicted point, recall NaN for a class with no
ground-truth point, and BF1 is NaN where either is NaN; BF1 is 0 where P = R = 0 (points on both sides,
no hit).

:class:`BoundaryF1` is vectorised: the points of one side are rasterised into a mask, dilated with the exact
structuring element ``{(dx, dy): dx^2 + dy^2 < tolerance^2}`` (for tolerance 3 the full 5 x 5 square), and
the other side's points (with multiplicity) are looked up in it. :func:`boundary_f1_reference` is the plain
point-by-point formulation, kept as the slow oracle of the tests and ``benchmarks/bench_bf1.py``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import cv2
import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from t4m.constants import NUM_CLASSES

__all__ = ["BoundaryF1", "boundary_f1_reference", "boundary_points", "disk_kernel", "f1_from_counts"]

COUNT_KEYS: tuple[str, ...] = ("pred_hits", "pred_points", "target_hits", "target_points")
"""Per-class counts behind the metric, in the order of :func:`f1_from_counts`."""


def boundary_points(mask: np.ndarray) -> np.ndarray:
    """(n, 2) int64 ``(row, col)`` points of every contour of a binary mask, duplicates kept.

    OpenCV ``findContours`` with ``RETR_LIST`` and ``CHAIN_APPROX_NONE`` on ``mask != 0``; the contours'
    point lists are concatenated in OpenCV's order.
    """
    image = np.ascontiguousarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(image, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2), dtype=np.int64)
    xy = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.int64)
    return xy[:, ::-1].copy()


def disk_kernel(tolerance: float) -> np.ndarray:
    """uint8 structuring element of the integer offsets ``(dx, dy)`` with ``dx^2 + dy^2 < tolerance^2``."""
    radius = max(0, math.ceil(tolerance) - 1)
    while (radius + 1) ** 2 < tolerance**2:  # guard against float rounding of ceil
        radius += 1
    d = np.arange(-radius, radius + 1)
    return ((d[:, None] ** 2 + d[None, :] ** 2) < tolerance**2).astype(np.uint8)


def _void_unobserved(pred: np.ndarray, target: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, ...]:
    return np.where(observed, pred, 0), np.where(observed, target, 0)


def _map_counts_fast(pred: np.ndarray, target: np.ndarray, kernel: np.ndarray, classes: Iterable[int]):
    """(4, len(classes)) int64 counts of one map (unobserved cells already void), vectorised."""
    classes = list(classes)
    counts = np.zeros((4, len(classes)), dtype=np.int64)
    for j, c in enumerate(classes):
        pred_mask = pred == c
        target_mask = target == c
        if not pred_mask.any() and not target_mask.any():
            continue
        p = boundary_points(pred_mask)
        g = boundary_points(target_mask)
        counts[1, j] = len(p)
        counts[3, j] = len(g)
        if len(p) == 0 or len(g) == 0:
            continue
        near_g = _near(g, pred.shape, kernel)
        near_p = _near(p, pred.shape, kernel)
        counts[0, j] = int(near_g[p[:, 0], p[:, 1]].sum())
        counts[2, j] = int(near_p[g[:, 0], g[:, 1]].sum())
    return counts


def _near(points: np.ndarray, shape: tuple[int, ...], kernel: np.ndarray) -> np.ndarray:
    """Cells within the tolerance of some point: the points rasterised, then dilated by ``kernel``."""
    raster = np.zeros(shape, dtype=np.uint8)
    raster[points[:, 0], points[:, 1]] = 1
    # cv2.dilate pads with a border value that never sets a cell, so edges are exact.
    return cv2.dilate(raster, kernel).astype(bool)


def f1_from_counts(
    pred_hits: np.ndarray | Tensor,
    pred_points: np.ndarray | Tensor,
    target_hits: np.ndarray | Tensor,
    target_points: np.ndarray | Tensor,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-class ``(precision, recall, bf1)`` float64 arrays from summed counts (NaN where undefined)."""
    ph, pp, th, tp = (
        np.asarray(torch.as_tensor(x).cpu(), dtype=np.float64)
        for x in (pred_hits, pred_points, target_hits, target_points)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        precision = np.where(pp > 0, ph / pp, np.nan)
        recall = np.where(tp > 0, th / tp, np.nan)
        total = precision + recall
        bf1 = np.where(total > 0, 2 * precision * recall / total, 0.0)
    bf1 = np.where(np.isnan(total), np.nan, bf1)
    return precision, recall, bf1


def _check_labels(num_classes: int, exclude_labels: Sequence[int]) -> tuple[int, ...]:
    if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 2:
        raise ValueError(f"num_classes must be an int >= 2 (void and one class), got {num_classes!r}.")
    bad = [label for label in exclude_labels if not 0 <= int(label) < num_classes]
    if bad:
        raise ValueError(f"exclude_labels {bad} are outside the label range [0, {num_classes - 1}].")
    return tuple(sorted({int(label) for label in exclude_labels}))


def _summary(precision, recall, bf1, num_classes: int, exclude: tuple[int, ...]) -> dict[str, object]:
    keep = [c for c in range(1, num_classes) if c not in exclude]
    for arr in (precision, recall, bf1):
        arr[0] = np.nan
    bf1 = bf1.copy()
    bf1[list(exclude)] = np.nan
    values = bf1[keep]
    mbf1 = float(np.nanmean(values)) if np.isfinite(values).any() else math.nan
    return {"bf1": bf1, "mbf1": mbf1, "precision": precision, "recall": recall}


class BoundaryF1(Metric):
    """Boundary F1 per class and mBF1 of predicted semantic maps (see the module docstring).

    Args:
        num_classes: number of labels (13); boundaries are scored for labels 1..num_classes-1.
        exclude_labels: labels left out of ``mbf1`` and reported as NaN in ``bf1`` (Replica: ``(5,)``).
        tolerance: a point matches when the other side has a point at squared distance < tolerance^2 cells.

    State (each (num_classes,) int64, summed over updates and processes, ``dist_reduce_fx="sum"``):
        pred_hits, pred_points, target_hits, target_points.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    pred_hits: Tensor
    pred_points: Tensor
    target_hits: Tensor
    target_points: Tensor

    def __init__(
        self,
        num_classes: int = NUM_CLASSES,
        exclude_labels: Sequence[int] = (),
        tolerance: float = 3,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.exclude_labels = _check_labels(num_classes, exclude_labels)
        if not tolerance > 0:
            raise ValueError(f"tolerance must be positive (cells), got {tolerance!r}.")
        self.num_classes = num_classes
        self.tolerance = tolerance
        self._kernel = disk_kernel(tolerance)
        for key in COUNT_KEYS:
            self.add_state(key, default=torch.zeros(num_classes, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, pred: Tensor, target: Tensor, observed: Tensor) -> None:
        """Add the boundary counts of a batch of maps.

        Args:
            pred: (B, Hm, Wm) integer predicted labels.
            target: (B, Hm, Wm) integer ground-truth labels.
            observed: (B, Hm, Wm) bool; unobserved cells are set to void in both maps.

        The contours are traced by OpenCV on the CPU (inputs on another device are copied); the states stay
        on the metric's device.
        """
        for name, value in (("pred", pred), ("target", target), ("observed", observed)):
            if not isinstance(value, Tensor):
                raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}.")
        for name, value in (("pred", pred), ("target", target)):
            if value.dtype == torch.bool or value.is_floating_point() or value.is_complex():
                raise ValueError(f"{name} must hold integer labels (torch.long), got dtype {value.dtype}.")
        if observed.dtype != torch.bool:
            raise ValueError(f"observed must be a bool mask, got dtype {observed.dtype}.")
        if pred.ndim != 3 or pred.shape != target.shape or pred.shape != observed.shape:
            raise ValueError(
                "pred, target and observed must all be (B, Hm, Wm); got "
                f"{tuple(pred.shape)}, {tuple(target.shape)} and {tuple(observed.shape)}."
            )
        p_all = pred.detach().cpu().numpy()
        t_all = target.detach().cpu().numpy()
        o_all = observed.detach().cpu().numpy()
        classes = range(1, self.num_classes)
        total = np.zeros((4, self.num_classes), dtype=np.int64)
        for p, t, o in zip(p_all, t_all, o_all, strict=True):
            p, t = _void_unobserved(p, t, o)
            total[:, 1:] += _map_counts_fast(p, t, self._kernel, classes)
        for key, row in zip(COUNT_KEYS, total, strict=True):
            state = getattr(self, key)
            state += torch.from_numpy(row).to(state.device)

    def compute(self) -> dict[str, Tensor]:
        """``bf1``, ``precision``, ``recall`` (num_classes,) float64 (NaN for void, excluded labels and
        undefined values; precision and recall are NaN only for void and undefined values) and ``mbf1``."""
        precision, recall, bf1 = f1_from_counts(*(getattr(self, key) for key in COUNT_KEYS))
        out = _summary(precision, recall, bf1, self.num_classes, self.exclude_labels)
        return {
            key: torch.tensor(value, dtype=torch.float64, device=self.pred_hits.device)
            for key, value in out.items()
        }


def boundary_f1_reference(
    preds: Iterable[np.ndarray | Tensor],
    targets: Iterable[np.ndarray | Tensor],
    observed: Iterable[np.ndarray | Tensor],
    num_classes: int = NUM_CLASSES,
    exclude_labels: Sequence[int] = (),
    tolerance: float = 3,
) -> dict[str, object]:
    """Slow oracle of :class:`BoundaryF1`: the plain point-by-point formulation, used by the tests and
    ``benchmarks/bench_bf1.py``.

    Args:
        preds, targets, observed: per-map (Hm, Wm) arrays (one per scene), same meaning as in
            :meth:`BoundaryF1.update`.

    Returns:
        ``bf1``, ``precision``, ``recall`` (num_classes,) float64 numpy arrays, ``mbf1`` float, and the
        summed ``counts`` (4, num_classes) int64 in the order pred_hits, pred_points, target_hits,
        target_points.

    For every class, every predicted boundary point is compared with every ground-truth point (and vice
    versa) by squared distance: O(n m) time per class.
    """
    exclude = _check_labels(num_classes, exclude_labels)
    counts = np.zeros((4, num_classes), dtype=np.int64)
    limit = tolerance**2
    for p, t, o in zip(preds, targets, observed, strict=True):
        p, t, o = (np.asarray(torch.as_tensor(x).cpu()) for x in (p, t, o))
        p, t = _void_unobserved(p, t, o.astype(bool))
        for c in range(1, num_classes):
            pts = boundary_points(p == c)
            gts = boundary_points(t == c)
            counts[1, c] += len(pts)
            counts[3, c] += len(gts)
            for sources, others, row in ((pts, gts, 0), (gts, pts, 2)):
                if len(others) == 0:
                    continue
                for point in sources:
                    d2 = ((others - point) ** 2).sum(axis=1)
                    if (d2 < limit).any():
                        counts[row, c] += 1
    precision, recall, bf1 = f1_from_counts(*counts)
    out = _summary(precision, recall, bf1, num_classes, exclude)
    out["counts"] = counts
    return out
