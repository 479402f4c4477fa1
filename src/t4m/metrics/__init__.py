"""Map metrics: the confusion-matrix family (Acc, mRecall, mPrecision, mIoU) and report formatting."""

from t4m.metrics.confusion import (
    MapMetrics,
    flatten_metrics,
    format_metrics_markdown,
    format_metrics_rich,
    format_percent,
    markdown_table,
)

__all__ = [
    "MapMetrics",
    "flatten_metrics",
    "format_metrics_markdown",
    "format_metrics_rich",
    "format_percent",
    "markdown_table",
]
