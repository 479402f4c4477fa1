"""The metric reports of an evaluation: Markdown, CSV, rich and the one-line summaries."""

from __future__ import annotations

import csv
import io

import torch
from rich.console import Console

from t4m.constants import CLASS_NAMES, FIREPLACE, NUM_CLASSES
from t4m.metrics import MapMetrics
from t4m.reporting import format_metrics_csv, format_metrics_markdown, format_metrics_rich, format_scores

NAMES4 = ("void", "a", "b", "c")


def four_class_results() -> dict[str, torch.Tensor]:
    metric = MapMetrics(num_classes=4, exclude_labels=(3,), class_names=NAMES4)
    target = torch.tensor([[[0, 0, 1, 2]]])
    pred = torch.tensor([[[0, 1, 1, 1]]])
    metric.update(pred, target, torch.ones(1, 1, 4, dtype=torch.bool))
    return metric.compute()


def test_markdown_report():
    text = format_metrics_markdown(four_class_results(), NAMES4, exclude_labels=(3,))
    lines = text.splitlines()
    assert [cell.strip() for cell in lines[0].split("|")[1:5]] == ["Acc", "mRecall", "mPrecision", "mIoU"]
    assert "50.00" in lines[2] and "27.78" in lines[2]  # acc 2/4, miou (1/2 + 1/3 + 0)/3
    row_b = next(line for line in lines if "| b " in line)
    assert [cell.strip() for cell in row_b.split("|")[3:6]] == ["0.00", "0.00", "—"]
    assert any("c *" in line for line in lines)
    assert "excluded from the means" in text


def test_csv_report_holds_fractions_and_the_means():
    text = format_metrics_csv(four_class_results(), NAMES4, exclude_labels=(3,))
    rows = list(csv.reader(io.StringIO(text)))
    assert text.endswith("\n") and rows[0] == ["label", "class", "excluded", "iou", "recall", "precision"]
    assert rows[2] == ["1", "a", "0", "0.333333", "1.000000", "0.333333"]
    assert rows[3] == ["2", "b", "0", "0.000000", "0.000000", ""]  # nothing predicted as b: NaN is empty
    assert rows[4][:3] == ["3", "c", "1"] and rows[5] == ["", "mean", "", "0.277778", "0.500000", "0.666667"]


def test_rich_report_renders():
    generator = torch.Generator().manual_seed(3)
    pred = torch.randint(0, NUM_CLASSES, (1, 6, 7), generator=generator)
    target = torch.randint(0, NUM_CLASSES, (1, 6, 7), generator=generator)
    metric = MapMetrics(exclude_labels=(FIREPLACE,))
    metric.update(pred, target, torch.rand(1, 6, 7, generator=generator) > 0.3)
    results = metric.compute()
    table = format_metrics_rich(results, CLASS_NAMES, exclude_labels=(FIREPLACE,))
    console = Console(record=True, width=120)
    console.print(table)
    text = console.export_text()
    assert "chest_of_drawers" in text and "fireplace *" in text and "mIoU" in text
    assert f"{100 * float(results['miou']):.2f}" in text


def test_scores_line_skips_absent_keys():
    assert (
        format_scores({"acc": 0.9012, "miou": float("nan")}, ("acc", "miou", "mbf1")) == "acc 90.12, miou —"
    )
