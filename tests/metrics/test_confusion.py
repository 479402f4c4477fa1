"""MapMetrics against hand-computed confusion matrices."""

from __future__ import annotations

import math

import pytest
import torch

from t4m.constants import FIREPLACE, NUM_CLASSES
from t4m.metrics import MapMetrics, flatten_metrics

NAMES4 = ("void", "a", "b", "c")

# Observed cells of a 4-class example as (ground truth, prediction) pairs; the confusion matrix they give,
# rows = ground truth, columns = prediction, counted by hand:
#   [[3, 1, 0, 0],
#    [0, 2, 1, 0],
#    [1, 0, 4, 1],
#    [0, 0, 0, 2]]
# total 15, trace 11; row sums 4, 3, 6, 2; column sums 4, 3, 5, 3.
PAIRS = [(0, 0)] * 3 + [(0, 1)] + [(1, 1)] * 2 + [(1, 2)] + [(2, 0)] + [(2, 2)] * 4 + [(2, 3)] + [(3, 3)] * 2
EXPECTED_CONFUSION = [[3, 1, 0, 0], [0, 2, 1, 0], [1, 0, 4, 1], [0, 0, 0, 2]]
EXPECTED_ACC = 11 / 15
EXPECTED_RECALL = [3 / 4, 2 / 3, 4 / 6, 2 / 2]
EXPECTED_PRECISION = [3 / 4, 2 / 3, 4 / 5, 2 / 3]
EXPECTED_IOU = [3 / (4 + 4 - 3), 2 / (3 + 3 - 2), 4 / (6 + 5 - 4), 2 / (2 + 3 - 2)]


def hand_example() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(1, 4, 5) maps: the 15 PAIRS on observed cells, then 5 unobserved cells holding junk labels."""
    target = torch.tensor([gt for gt, _ in PAIRS] + [-1, 7, 99, 2, 0])
    pred = torch.tensor([p for _, p in PAIRS] + [3, -5, 0, 42, 1])
    observed = torch.tensor([True] * len(PAIRS) + [False] * 5)
    return pred.reshape(1, 4, 5), target.reshape(1, 4, 5), observed.reshape(1, 4, 5)


def assert_close(actual: torch.Tensor, expected: list[float] | float) -> None:
    torch.testing.assert_close(actual, torch.tensor(expected, dtype=torch.float64), equal_nan=True)


def test_hand_computed_confusion_and_metrics():
    metric = MapMetrics(num_classes=4, class_names=NAMES4)
    metric.update(*hand_example())
    results = metric.compute()
    assert results["confusion"].dtype == torch.long
    assert results["confusion"].tolist() == EXPECTED_CONFUSION
    assert_close(results["acc"], EXPECTED_ACC)
    assert_close(results["recall"], EXPECTED_RECALL)
    assert_close(results["precision"], EXPECTED_PRECISION)
    assert_close(results["iou"], EXPECTED_IOU)
    assert_close(results["miou"], sum(EXPECTED_IOU) / 4)
    assert_close(results["mrecall"], sum(EXPECTED_RECALL) / 4)
    assert_close(results["mprecision"], sum(EXPECTED_PRECISION) / 4)


def test_excluded_label_is_removed_as_the_published_evaluation_does():
    # The published evaluation zeroes the excluded label's row and column of the confusion matrix first:
    #   [[3, 1, 0, 0],
    #    [0, 2, 0, 0],
    #    [0, 0, 0, 0],
    #    [0, 0, 0, 2]]   total 8, trace 7; row sums 4, 2, 0, 2; column sums 3, 3, 0, 2.
    metric = MapMetrics(num_classes=4, exclude_labels=(2,), class_names=NAMES4)
    metric.update(*hand_example())
    results = metric.compute()
    nan = math.nan
    assert results["confusion"].tolist() == EXPECTED_CONFUSION  # the raw counts are still reported
    assert_close(results["acc"], 7 / 8)
    assert_close(results["recall"], [3 / 4, 2 / 2, nan, 2 / 2])
    assert_close(results["precision"], [3 / 3, 2 / 3, nan, 2 / 2])
    assert_close(results["iou"], [3 / 4, 2 / 3, nan, 2 / 2])
    assert_close(results["miou"], (3 / 4 + 2 / 3 + 1) / 3)
    assert_close(results["mrecall"], (3 / 4 + 1 + 1) / 3)
    assert_close(results["mprecision"], (1 + 2 / 3 + 1) / 3)


def test_absent_class_is_nan_and_ignored_in_means():
    # Class 3 appears neither in gt nor in prediction; class 2 only in gt (never predicted).
    target = torch.tensor([[[0, 0, 1, 2]]])
    pred = torch.tensor([[[0, 1, 1, 1]]])
    observed = torch.ones(1, 1, 4, dtype=torch.bool)
    metric = MapMetrics(num_classes=4, class_names=NAMES4)
    metric.update(pred, target, observed)
    results = metric.compute()
    assert results["confusion"].tolist() == [[1, 1, 0, 0], [0, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]]
    assert_close(results["acc"], 2 / 4)
    assert_close(results["iou"], [1 / 2, 1 / 3, 0.0, math.nan])
    assert_close(results["recall"], [1 / 2, 1.0, 0.0, math.nan])
    assert_close(results["precision"], [1.0, 1 / 3, math.nan, math.nan])
    assert_close(results["miou"], (1 / 2 + 1 / 3 + 0.0) / 3)
    assert_close(results["mrecall"], (1 / 2 + 1.0 + 0.0) / 3)
    assert_close(results["mprecision"], (1.0 + 1 / 3) / 2)


def test_nothing_observed_gives_nan():
    metric = MapMetrics()
    zeros = torch.zeros(2, 3, 3, dtype=torch.long)
    metric.update(zeros, zeros, torch.zeros(2, 3, 3, dtype=torch.bool))
    results = metric.compute()
    assert int(results["confusion"].sum()) == 0
    for key in ("acc", "miou", "mrecall", "mprecision"):
        assert math.isnan(float(results[key]))


def test_unobserved_cells_are_ignored():
    pred, target, observed = hand_example()
    metric = MapMetrics(num_classes=4, class_names=NAMES4)
    metric.update(pred, target, observed)
    # Changing anything on unobserved cells must not change the counts.
    pred2, target2 = pred.clone(), target.clone()
    pred2[~observed] = 0
    target2[~observed] = 3
    other = MapMetrics(num_classes=4, class_names=NAMES4)
    other.update(pred2, target2, observed)
    assert torch.equal(metric.compute()["confusion"], other.compute()["confusion"])


def random_batch(generator: torch.Generator, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    pred = torch.randint(0, NUM_CLASSES, (batch, 6, 7), generator=generator)
    target = torch.randint(0, NUM_CLASSES, (batch, 6, 7), generator=generator)
    observed = torch.rand(batch, 6, 7, generator=generator) > 0.3
    return pred, target, observed


def test_two_batches_equal_one_concatenated_batch():
    generator = torch.Generator().manual_seed(0)
    first, second = random_batch(generator, 2), random_batch(generator, 3)
    split = MapMetrics(exclude_labels=(FIREPLACE,))
    split.update(*first)
    split.update(*second)
    joined = MapMetrics(exclude_labels=(FIREPLACE,))
    joined.update(*(torch.cat([a, b]) for a, b in zip(first, second, strict=True)))
    split_results, joined_results = split.compute(), joined.compute()
    assert split_results.keys() == joined_results.keys()
    for key in split_results:
        torch.testing.assert_close(split_results[key], joined_results[key], equal_nan=True)


def test_state_is_summed_on_merge_and_reset():
    generator = torch.Generator().manual_seed(1)
    first, second = random_batch(generator, 2), random_batch(generator, 2)
    a, b, both = MapMetrics(), MapMetrics(), MapMetrics()
    a.update(*first)
    b.update(*second)
    both.update(*first)
    both.update(*second)
    a.merge_state(b)  # uses the same dist_reduce_fx as DDP synchronisation
    assert torch.equal(a.compute()["confusion"], both.compute()["confusion"])
    a.reset()
    assert int(a.confusion.sum()) == 0


def test_accepts_other_integer_dtypes():
    pred, target, observed = hand_example()
    metric = MapMetrics(num_classes=4, class_names=NAMES4)
    metric.update(pred.to(torch.int32), target.to(torch.int16), observed)
    assert metric.compute()["confusion"].tolist() == EXPECTED_CONFUSION


@pytest.mark.parametrize(
    ("pred", "target", "observed", "message"),
    [
        (
            torch.zeros(1, 2, 2),
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.ones(1, 2, 2, dtype=torch.bool),
            "pred must hold integer labels",
        ),
        (
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.zeros(1, 2, 2, dtype=torch.bool),
            torch.ones(1, 2, 2, dtype=torch.bool),
            "target must hold integer labels",
        ),
        (
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.ones(1, 2, 2, dtype=torch.long),
            "observed must be a bool mask",
        ),
        (
            torch.zeros(2, 2, dtype=torch.long),
            torch.zeros(2, 2, dtype=torch.long),
            torch.ones(2, 2, dtype=torch.bool),
            r"shape \(B, Hm, Wm\), got \(2, 2\)",
        ),
        (
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.zeros(1, 2, 3, dtype=torch.long),
            torch.ones(1, 2, 2, dtype=torch.bool),
            r"share one \(B, Hm, Wm\) shape",
        ),
        (
            torch.full((1, 2, 2), 13),
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.ones(1, 2, 2, dtype=torch.bool),
            r"pred holds labels in \[13, 13\].*\[0, 12\]",
        ),
        (
            torch.zeros(1, 2, 2, dtype=torch.long),
            torch.full((1, 2, 2), -1),
            torch.ones(1, 2, 2, dtype=torch.bool),
            r"target holds labels in \[-1, -1\]",
        ),
    ],
)
def test_bad_inputs_raise_clear_errors(pred, target, observed, message):
    with pytest.raises(ValueError, match=message):
        MapMetrics().update(pred, target, observed)


def test_non_tensor_input_raises_type_error():
    with pytest.raises(TypeError, match=r"pred must be a torch\.Tensor"):
        MapMetrics().update(
            [[[0]]], torch.zeros(1, 1, 1, dtype=torch.long), torch.ones(1, 1, 1, dtype=torch.bool)
        )


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="outside the label range"):
        MapMetrics(exclude_labels=(13,))
    with pytest.raises(ValueError, match="class_names has 4 names but num_classes is 13"):
        MapMetrics(class_names=NAMES4)
    with pytest.raises(ValueError, match="num_classes must be a positive int"):
        MapMetrics(num_classes=0, class_names=())


def test_flatten_metrics():
    metric = MapMetrics(num_classes=4, class_names=NAMES4)
    metric.update(*hand_example())
    flat = flatten_metrics(metric.compute(), prefix="val/", class_names=NAMES4)
    assert set(flat) == {"val/acc", "val/miou", "val/mrecall", "val/mprecision"} | {
        f"val/{key}/{name}" for key in ("iou", "recall", "precision") for name in NAMES4
    }
    assert all(isinstance(value, float) for value in flat.values())
    assert flat["val/acc"] == pytest.approx(EXPECTED_ACC)
    assert flat["val/iou/b"] == pytest.approx(4 / 7)
    assert flat["val/precision/c"] == pytest.approx(2 / 3)


def test_flatten_metrics_default_names():
    metric = MapMetrics()
    metric.update(*random_batch(torch.Generator().manual_seed(2), 1))
    flat = flatten_metrics(metric.compute())
    assert "iou/chair" in flat and "acc" in flat and "confusion" not in flat
    with pytest.raises(ValueError, match="13 classes but 4 names"):
        flatten_metrics(metric.compute(), class_names=NAMES4)


def test_flatten_metrics_keeps_other_scalars_and_skips_the_rest() -> None:
    results = {
        "acc": torch.tensor(0.5),
        "miou": torch.tensor(0.25),
        "depth_mae": torch.tensor(0.75),
        "confusion": torch.zeros(13, 13),
        "scenes": {"env": {"acc": 0.5}},
    }
    assert flatten_metrics(results, prefix="val/") == {
        "val/acc": 0.5,
        "val/miou": 0.25,
        "val/depth_mae": 0.75,
    }
