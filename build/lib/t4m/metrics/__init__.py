"""Map metrics: the confusion-matrix family (Acc, mRecall, mPrecision, mIoU), boundary F1 (mBF1) and report
formatting."""

from t4m.metrics.boundary import BoundaryF1, boundary_f1_reference
from t4m.metrics.confusion import (
    MapMetrics,
    flatten_metrics,
    format_metrics_markdown,
    format_metrics_rich,
    format_percent,
    markdown_table,
)

__all__ = [
    "BoundaryF1",
    "MapMetrics",
    "boundary_f1_reference",
    "flatten_metrics",
    "format_metrics_markdown",
    "format_metrics_rich",
    "format_percent",
    "markdown_table",
]
