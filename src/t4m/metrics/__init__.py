"""Map metrics: the confusion-matrix family (Acc, mRecall, mPrecision, mIoU) and boundary F1 (mBF1); the
depth error of predicted depth.

Their tables are written by :mod:`t4m.reporting`.
"""

from t4m.metrics.boundary import BoundaryF1, boundary_f1_reference
from t4m.metrics.confusion import PER_CLASS_KEYS, SUMMARY_KEYS, MapMetrics, flatten_metrics
from t4m.metrics.depth import DepthErrors

SCENE_KEYS: tuple[str, ...] = ("acc", "miou", "mbf1")
"""Per-scene scalars of a whole-floor evaluation (:class:`MapMetrics`' acc and miou, :class:`BoundaryF1`'s
mbf1): in its results, ``metrics.json`` (``scenes/{env}/{key}``) and the reports."""

__all__ = [
    "PER_CLASS_KEYS",
    "SCENE_KEYS",
    "SUMMARY_KEYS",
    "BoundaryF1",
    "DepthErrors",
    "MapMetrics",
    "boundary_f1_reference",
    "flatten_metrics",
]
