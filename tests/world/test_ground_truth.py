"""Ground-truth maps: analytic box-top rasterisation, and agreement with projected per-pixel labels."""

from __future__ import annotations

import math

import torch

from t4m.world import (
    crop_world_shift,
    get_preset,
    observed_mask,
    projected_labels,
    scene_from_boxes,
    topdown_labels,
)
from t4m.world.ground_truth import labelled_y_min


def test_topdown_labels_rasterise_the_highest_non_ceiling_box() -> None:
    lo = torch.tensor([[-1.0, -0.1, -1.0], [0.5, 0.0, 0.2], [0.8, 0.0, 0.2], [-1.0, 2.5, -1.0]])
    hi = torch.tensor([[3.0, 0.0, 3.0], [1.0, 0.75, 0.6], [1.2, 0.9, 0.4], [3.0, 2.6, 3.0]])
    scene = scene_from_boxes(lo, hi, torch.tensor([0, 7, 4, 9]), ceiling_index=3)
    labels = topdown_labels(scene, torch.tensor([0.0, 0.0, 0.0]), (20, 20), 0.1)
    expected = torch.zeros(20, 20, dtype=torch.long)
    expected[2:7, 5:11] = 7  # rows round(0.2/0.1)..round(0.6/0.1), cols round(0.5/0.1)..round(1.0/0.1)
    expected[2:5, 8:13] = 4  # the higher box wins where both cover a cell
    assert torch.equal(labels, expected)


def test_y_min_is_the_lowest_labelled_box_bottom_on_the_map() -> None:
    lo = torch.tensor([[0.2, 3.3, 0.2], [0.5, 3.1, 0.5], [5.0, 2.0, 5.0], [0.3, 2.5, 0.3], [-1.0, 2.9, -1.0]])
    hi = torch.tensor([[0.6, 3.8, 0.6], [0.9, 3.5, 0.9], [5.5, 2.4, 5.5], [0.4, 2.6, 0.4], [3.0, 6.0, 3.0]])
    # a raised floor: labelled boxes from 3.1 m; a lower labelled box off the map, a lower void box, a
    # lower ceiling box
    scene = scene_from_boxes(lo, hi, torch.tensor([3, 5, 2, 0, 9]), ceiling_index=4)
    shift = torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64)
    assert labelled_y_min(scene, shift, (20, 20), 0.1) == float(torch.tensor(3.1))
    assert (
        labelled_y_min(scene, shift + torch.tensor([10.0, 0.0, 10.0], dtype=torch.float64), (20, 20), 0.1)
        == 0.0
    )


def test_crop_is_centred_ahead_of_the_cameras() -> None:
    positions = torch.tensor([[1.0, 1.25, 2.0], [1.0, 1.25, 2.1]])
    yaw = torch.tensor([math.pi / 2, math.pi / 2])  # looking along +x
    shift = crop_world_shift(positions, yaw, (100, 100), 0.05, ahead=0.4)
    centre = shift[[0, 2]] + 49.5 * 0.05
    torch.testing.assert_close(centre, torch.tensor([1.0 + 2.0, 2.05], dtype=torch.float64))
    assert shift.dtype == torch.float64 and shift[1] == 0


def test_seg_gt_projection_matches_ground_truth_on_observed_cells(tiny_crops) -> None:
    spec = get_preset("tiny")
    correct = total = 0
    for crop in tiny_crops:
        projected, observed = projected_labels(
            crop.label,
            crop.depth,
            crop.pose,
            crop.intrinsics,
            crop.world_shift,
            spec.map_size,
            spec.resolution,
        )
        assert torch.equal(observed, crop.observed)
        assert torch.equal(
            observed,
            observed_mask(
                crop.depth, crop.pose, crop.intrinsics, crop.world_shift, spec.map_size, spec.resolution
            ),
        )
        correct += int((projected[observed] == crop.semmap[observed]).sum())
        total += int(observed.sum())
    accuracy = correct / total
    print(
        f"Seg GT -> Proj accuracy on {len(tiny_crops)} tiny crops: {accuracy:.4f} over {total} observed cells"
    )
    assert accuracy >= 0.95


def test_crops_observe_objects(tiny_crops) -> None:
    for crop in tiny_crops:
        assert int(crop.observed.sum()) > 200
        assert float((crop.semmap[crop.observed] > 0).float().mean()) > 0.03
