"""The metric tables of an evaluation: summary, per class, boundary F1 and per scene, as Markdown, CSV
and rich tables for the terminal, plus the one-line summaries ``t4m-train`` and ``t4m-eval`` print.

Inputs are the results of :meth:`MapMetrics.compute <t4m.metrics.MapMetrics.compute>` (crops) or
:func:`t4m.evaluation.evaluate_tours` (whole floors); values are fractions, shown in percent with 2
decimals (CSV: fractions with 6 decimals).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import rich.table
from rich.console import Group
from torch import Tensor

from t4m.constants import CLASS_NAMES
from t4m.metrics import PER_CLASS_KEYS, SCENE_KEYS, SUMMARY_KEYS
from t4m.reporting.table import MISSING, Cell, Table, format_percent, markdown_table, render

__all__ = [
    "CSV_COLUMNS",
    "HEADERS",
    "format_baseline",
    "format_floor_markdown",
    "format_floor_rich",
    "format_metrics_csv",
    "format_metrics_markdown",
    "format_metrics_rich",
    "format_scores",
]

HEADERS: dict[str, str] = {
    "acc": "Acc",
    "mrecall": "mRecall",
    "mprecision": "mPrecision",
    "miou": "mIoU",
    "iou": "IoU",
    "recall": "Recall",
    "precision": "Precision",
}
"""Display names of the metric keys."""
CSV_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("iou", "miou", "iou"),
    ("recall", "mrecall", "recall"),
    ("precision", "mprecision", "precision"),
    ("bf1", "mbf1", "bf1"),
)
"""(column, results key of the mean, results key of the per-class values) of :func:`format_metrics_csv`."""


def format_scores(values: Mapping[str, float | Tensor], keys: Sequence[str]) -> str:
    """``keys`` present in ``values`` as one line in percent: ``"acc 90.12, miou 40.44"``."""
    return ", ".join(f"{key} {format_percent(values[key])}" for key in keys if key in values)


def format_baseline(results: Mapping[str, Tensor], baseline: Mapping[str, Tensor]) -> str:
    """The run's mIoU beside the mIoU of predicting the most frequent training label everywhere."""
    return (
        f"mIoU {100 * float(results['miou']):.2f}% vs {100 * float(baseline['miou']):.2f}% "
        f"when predicting the most frequent training label everywhere"
    )


def _per_class_rows(
    results: Mapping[str, Tensor], class_names: Sequence[str], exclude_labels: Sequence[int]
) -> list[list[str]]:
    rows = []
    for label, name in enumerate(class_names):
        cells = [format_percent(results[key][label]) if key in results else MISSING for key in PER_CLASS_KEYS]
        rows.append([str(label), name + (" *" if label in exclude_labels else ""), *cells])
    return rows


def format_metrics_markdown(
    results: Mapping[str, Tensor],
    class_names: Sequence[str] = CLASS_NAMES,
    exclude_labels: Sequence[int] = (),
) -> str:
    """Markdown report of :meth:`MapMetrics.compute` results, values in percent with 2 decimals.

    A summary table (Acc, mRecall, mPrecision, mIoU) then a per-class table (IoU, Recall, Precision);
    labels in ``exclude_labels`` are marked with "*" (removed from every metric).
    """
    summary = markdown_table(
        [HEADERS[key] for key in SUMMARY_KEYS],
        [[format_percent(results.get(key)) for key in SUMMARY_KEYS]],
        align="r" * len(SUMMARY_KEYS),
    )
    per_class = markdown_table(
        ["label", "class", *(HEADERS[key] for key in PER_CLASS_KEYS)],
        _per_class_rows(results, class_names, exclude_labels),
        align="rl" + "r" * len(PER_CLASS_KEYS),
    )
    text = summary + "\n\n" + per_class
    if exclude_labels:
        text += "\n\n\\* excluded from the means"
    return text + "\n"


def format_metrics_rich(
    results: Mapping[str, Tensor],
    class_names: Sequence[str] = CLASS_NAMES,
    exclude_labels: Sequence[int] = (),
) -> rich.table.Table:
    """Rich table of :meth:`MapMetrics.compute` results (percent, 2 decimals).

    One row per class with IoU, Recall and Precision, a final "mean" row with mIoU, mRecall and mPrecision,
    and Acc with the means in the caption; labels in ``exclude_labels`` are marked with "*".
    """
    caption = " · ".join(f"{HEADERS[key]} {format_percent(results.get(key))}" for key in SUMMARY_KEYS)
    if exclude_labels:
        caption += " (* excluded from the means)"
    table = rich.table.Table(title="Map metrics (%)", caption=caption)
    table.add_column("label", justify="right")
    table.add_column("class")
    for key in PER_CLASS_KEYS:
        table.add_column(HEADERS[key], justify="right")
    for row in _per_class_rows(results, class_names, exclude_labels):
        table.add_row(*row)
    table.add_section()
    table.add_row(
        "",
        "mean",
        *(format_percent(results.get("m" + key)) for key in PER_CLASS_KEYS),
        style="bold",
    )
    return table


def _fraction(value: Any) -> Cell:
    value = float(value)
    return Cell(None if math.isnan(value) else value, None, decimals=6)


def format_metrics_csv(
    results: Mapping[str, Any],
    class_names: Sequence[str] = CLASS_NAMES,
    exclude_labels: Sequence[int] | None = None,
) -> str:
    """The per-class table of :meth:`MapMetrics.compute <t4m.metrics.MapMetrics.compute>` or
    :func:`~t4m.evaluation.evaluate_tours` results as CSV, fractions in [0, 1] (empty: NaN, a label without
    cells).

    Columns ``label, class, excluded, iou, recall, precision`` and ``bf1`` where the results have boundary
    F1 (whole floors); one row per label (``excluded`` 1: left out of the means), then a ``mean`` row
    (mIoU, mRecall, mPrecision, mBF1). ``exclude_labels`` default: the results' own.
    """
    exclude = set(results.get("exclude_labels", ()) if exclude_labels is None else exclude_labels)
    columns = [c for c in CSV_COLUMNS if c[2] in results]
    rows: list[list[str | Cell]] = [
        [
            str(label),
            name,
            str(int(label in exclude)),
            *(_fraction(results[key][label]) for *_, key in columns),
        ]
        for label, name in enumerate(class_names)
    ]
    rows.append(["", "mean", "", *(_fraction(results[mean]) for _, mean, _ in columns)])
    headers = ["label", "class", "excluded", *(name for name, _, _ in columns)]
    table = Table("", headers, [False] * 3 + [True] * len(columns), rows)
    return render(table, "csv") + "\n"


def _boundary_rows(results: Mapping[str, Any], class_names: Sequence[str]) -> list[list[str]]:
    exclude = results.get("exclude_labels", ())
    return [
        [
            str(label),
            name + (" *" if label in exclude else ""),
            *(format_percent(results[key][label]) for key in ("bf1", "bf1_precision", "bf1_recall")),
        ]
        for label, name in enumerate(class_names)
        if label > 0
    ]


def _scene_rows(results: Mapping[str, Any]) -> list[list[str]]:
    return [
        [env, str(scene["frames"]), *(format_percent(scene[key]) for key in SCENE_KEYS)]
        for env, scene in results.get("scenes", {}).items()
    ]


def format_floor_markdown(results: Mapping[str, Any], class_names: Sequence[str] = CLASS_NAMES) -> str:
    """Markdown report of :func:`~t4m.evaluation.evaluate_tours` results, percent with 2 decimals.

    The map metrics (:func:`format_metrics_markdown`), then mBF1 with per-class boundary F1, precision and
    recall, then one row per scene (frames, Acc, mIoU, mBF1).
    """
    exclude = tuple(results.get("exclude_labels", ()))
    scenes = results.get("scenes", {})
    parts = [
        f"# Whole-floor evaluation ({len(scenes)} scene{'' if len(scenes) == 1 else 's'})",
        format_metrics_markdown(results, class_names, exclude).rstrip("\n"),
        f"## Boundary F1\n\nmBF1 {format_percent(results['mbf1'])}",
        markdown_table(
            ["label", "class", "BF1", "Precision", "Recall"],
            _boundary_rows(results, class_names),
            align="rlrrr",
        ),
        "## Scenes",
        markdown_table(["scene", "frames", "Acc", "mIoU", "mBF1"], _scene_rows(results), align="lrrrr"),
    ]
    return "\n\n".join(parts) + "\n"


def format_floor_rich(results: Mapping[str, Any], class_names: Sequence[str] = CLASS_NAMES) -> Group:
    """Rich tables of :func:`~t4m.evaluation.evaluate_tours` results: map metrics, boundary F1 and scenes
    (percent)."""
    exclude = tuple(results.get("exclude_labels", ()))
    boundary = rich.table.Table(title="Boundary F1 (%)", caption=f"mBF1 {format_percent(results['mbf1'])}")
    for header, justify in (
        ("label", "right"),
        ("class", "left"),
        ("BF1", "right"),
        ("Precision", "right"),
        ("Recall", "right"),
    ):
        boundary.add_column(header, justify=justify)
    for row in _boundary_rows(results, class_names):
        boundary.add_row(*row)
    scenes = rich.table.Table(title="Scenes (%)")
    for header in ("scene", "frames", "Acc", "mIoU", "mBF1"):
        scenes.add_column(header, justify="left" if header == "scene" else "right")
    for row in _scene_rows(results):
        scenes.add_row(*row)
    return Group(format_metrics_rich(results, class_names, exclude), boundary, scenes)
