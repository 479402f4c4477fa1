"""Boundary F1 (mBF1): hand-made contours, the point-by-point oracle, summing over scenes, void, exclusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t4m.metrics import BoundaryF1, boundary_f1_reference
from t4m.metrics.boundary import COUNT_KEYS, boundary_points, disk_kernel


def _t(*arrays: np.ndarray) -> list[torch.Tensor]:
    return [torch.as_tensor(a) for a in arrays]


def _counts(metric: BoundaryF1) -> np.ndarray:
    return np.stack([getattr(metric, key).numpy() for key in COUNT_KEYS])


def _run(pred: np.ndarray, target: np.ndarray, observed: np.ndarray | None = None, **kwargs) -> BoundaryF1:
    """Metric updated with a (B, H, W) batch (or one (H, W) map)."""
    if pred.ndim == 2:
        pred, target = pred[None], target[None]
        observed = None if observed is None else observed[None]
    if observed is None:
        observed = np.ones(pred.shape, dtype=bool)
    metric = BoundaryF1(**kwargs)
    metric.update(*_t(pred.astype(np.int64), target.astype(np.int64), observed))
    return metric


def random_maps(shape: tuple[int, int], seed: int, classes: int = 13, scale: int = 6) -> np.ndarray:
    """Blobby labels: a coarse random label grid upsampled (nearest) plus a few speckles."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, classes, size=(shape[0] // scale + 1, shape[1] // scale + 1))
    labels = np.kron(coarse, np.ones((scale, scale), dtype=np.int64))[: shape[0], : shape[1]]
    speckle = rng.random(shape) < 0.02
    labels[speckle] = rng.integers(0, classes, size=int(speckle.sum()))
    return labels


def perturb(labels: np.ndarray, seed: int, classes: int = 13) -> np.ndarray:
    """A prediction near ``labels``: shifted by a cell or two, with some cells relabelled."""
    rng = np.random.default_rng(seed)
    pred = np.roll(labels, shift=(int(rng.integers(-2, 3)), int(rng.integers(-2, 3))), axis=(0, 1))
    flip = rng.random(labels.shape) < 0.05
    pred[flip] = rng.integers(0, classes, size=int(flip.sum()))
    return pred


def test_boundary_points_keep_duplicates_of_thin_lines() -> None:
    mask = np.zeros((6, 6), dtype=bool)
    mask[1:4, 1] = True  # a vertical line of 3 cells: traced down and back up
    points = boundary_points(mask)
    assert len(points) == 4
    assert sorted(map(tuple, points.tolist())) == [(1, 1), (2, 1), (2, 1), (3, 1)]


def test_disk_kernel_is_the_exact_offset_set() -> None:
    assert (disk_kernel(3) == 1).all() and disk_kernel(3).shape == (5, 5)  # 2^2 + 2^2 = 8 < 9
    assert (disk_kernel(2) == 1).all() and disk_kernel(2).shape == (3, 3)
    k = disk_kernel(2.5)  # (2, 2) -> 8 >= 6.25 out, (2, 1) -> 5 in
    assert k.shape == (5, 5) and k[0, 0] == 0 and k[0, 1] == 1 and k[2, 2] == 1
    assert disk_kernel(1).shape == (1, 1)


def test_square_shifted_by_one_cell_matches_everywhere() -> None:
    target = np.zeros((30, 30), dtype=np.int64)
    target[10:20, 10:20] = 3
    pred = np.roll(target, 1, axis=1)
    out = _run(pred, target).compute()
    assert out["precision"][3] == 1 and out["recall"][3] == 1 and out["bf1"][3] == 1
    assert out["mbf1"] == 1
    assert torch.isnan(out["bf1"][0]) and torch.isnan(out["bf1"][1])  # void and absent classes


def test_square_shifted_by_three_cells_by_hand() -> None:
    # GT square cols 10..19, prediction cols 13..22: 36 boundary points each. Predicted hits: top and bottom
    # rows 9 of 10 (col 22 is at distance 3), left side rows 11, 12, 17, 18 (near the GT top/bottom rows),
    # right side none: 22. The GT side is the mirror image.
    target = np.zeros((30, 40), dtype=np.int64)
    target[10:20, 10:20] = 7
    pred = np.roll(target, 3, axis=1)
    metric = _run(pred, target)
    counts = _counts(metric)[:, 7]
    assert counts.tolist() == [22, 36, 22, 36]
    out = metric.compute()
    assert out["bf1"][7].item() == pytest.approx(22 / 36)
    assert out["mbf1"].item() == pytest.approx(22 / 36)


def test_distance_threshold_is_strict() -> None:
    target = np.zeros((20, 20), dtype=np.int64)
    pred = np.zeros((20, 20), dtype=np.int64)
    target[5, 5] = 2
    pred[7, 7] = 2  # squared distance 8: a hit
    target[12, 5] = 4
    pred[12, 8] = 4  # squared distance 9: not a hit
    counts = _counts(_run(pred, target))
    assert counts[:, 2].tolist() == [1, 1, 1, 1]
    assert counts[:, 4].tolist() == [0, 1, 0, 1]
    out = _run(pred, target).compute()
    assert out["bf1"][4] == 0 and out["bf1"][2] == 1  # P = R = 0 gives BF1 0, not NaN


@pytest.mark.parametrize("shape", [(40, 40), (33, 57), (64, 21)])
@pytest.mark.parametrize("tolerance", [3, 2.5])
def test_matches_point_by_point_reference_on_random_maps(shape: tuple[int, int], tolerance: float) -> None:
    seeds = range(3)
    targets = [random_maps(shape, seed) for seed in seeds]
    preds = [perturb(t, seed + 100) for seed, t in zip(seeds, targets, strict=True)]
    rng = np.random.default_rng(7)
    observed = [rng.random(shape) < 0.9 for _ in seeds]
    metric = BoundaryF1(tolerance=tolerance)
    metric.update(*_t(np.stack(preds), np.stack(targets), np.stack(observed)))
    ref = boundary_f1_reference(preds, targets, observed, tolerance=tolerance)
    assert (_counts(metric) == ref["counts"]).all()
    assert ref["counts"][1, 1:].min() > 0  # every class has boundaries: a meaningful comparison
    out = metric.compute()
    for key in ("bf1", "precision", "recall"):
        np.testing.assert_array_equal(out[key].numpy(), ref[key])
    assert out["mbf1"].item() == ref["mbf1"]


def test_counts_are_summed_over_updates_before_dividing() -> None:
    shape = (36, 36)
    t1, t2 = random_maps(shape, 1, classes=4), random_maps(shape, 2, classes=4)
    p1, p2 = perturb(t1, 11, classes=4), perturb(t2, 12, classes=4)
    p2[:, :18] = 0  # make the two scenes score very differently
    both = BoundaryF1()
    both.update(*_t(p1[None], t1[None], np.ones((1, *shape), bool)))
    both.update(*_t(p2[None], t2[None], np.ones((1, *shape), bool)))
    first, second = _run(p1, t1), _run(p2, t2)
    assert (_counts(both) == _counts(first) + _counts(second)).all()

    # One computation on both scenes side by side, 3 void columns apart (distance >= 4: no cross matches).
    gap = np.zeros((shape[0], 3), dtype=np.int64)
    side_by_side = _run(np.hstack([p1, gap, p2]), np.hstack([t1, gap, t2]))
    assert (_counts(side_by_side) == _counts(both)).all()

    ref = boundary_f1_reference([p1, p2], [t1, t2], [np.ones(shape, bool)] * 2)
    out = both.compute()
    np.testing.assert_array_equal(out["bf1"].numpy(), ref["bf1"])
    # ... which is not the mean of the per-scene scores.
    per_scene = (first.compute()["bf1"] + second.compute()["bf1"]) / 2
    assert not torch.allclose(per_scene[1:4], out["bf1"][1:4])


def test_merged_states_equal_sequential_updates() -> None:
    """The states reduce by sum (what DDP's sync does): merging two metrics equals one that saw both."""
    shape = (30, 30)
    maps = [(perturb(random_maps(shape, s), s + 5), random_maps(shape, s)) for s in (3, 4)]
    a, b, both = BoundaryF1(), BoundaryF1(), BoundaryF1()
    for metric, (p, t) in ((a, maps[0]), (b, maps[1])):
        metric.update(*_t(p[None], t[None], np.ones((1, *shape), bool)))
        both.update(*_t(p[None], t[None], np.ones((1, *shape), bool)))
    assert all(a._reductions[key] is not None for key in COUNT_KEYS)
    a.merge_state(b)
    assert (_counts(a) == _counts(both)).all()


def test_unobserved_cells_become_void() -> None:
    target = np.zeros((30, 30), dtype=np.int64)
    target[5:25, 5:25] = 6
    pred = target.copy()
    pred[20:30, :] = 9  # wrong, but only where unobserved
    observed = np.zeros((30, 30), dtype=bool)
    observed[:20, :] = True
    masked = _run(pred, target, observed)
    explicit = _run(np.where(observed, pred, 0), np.where(observed, target, 0))
    assert (_counts(masked) == _counts(explicit)).all()
    out = masked.compute()
    assert out["bf1"][6] == 1 and torch.isnan(out["bf1"][9])
    assert _counts(masked)[1, 6] > 0  # the square's boundary now runs along the void cut


def test_excluded_labels_are_left_out_of_the_mean() -> None:
    target = random_maps((48, 48), 9)
    pred = perturb(target, 19)
    full = _run(pred, target).compute()
    replica = _run(pred, target, exclude_labels=(5,)).compute()
    assert torch.isnan(replica["bf1"][5]) and not torch.isnan(full["bf1"][5])
    assert replica["precision"][5] == full["precision"][5]  # only the means drop the label
    expected = np.nanmean(np.delete(full["bf1"].numpy()[1:], 4))
    assert replica["mbf1"].item() == pytest.approx(expected)
    assert full["mbf1"].item() == pytest.approx(np.nanmean(full["bf1"].numpy()[1:]))
    ref = boundary_f1_reference([pred], [target], [np.ones_like(target, bool)], exclude_labels=(5,))
    assert replica["mbf1"].item() == ref["mbf1"]


def test_undefined_values_and_empty_metric() -> None:
    target = np.zeros((20, 20), dtype=np.int64)
    target[2:6, 2:6] = 1
    pred = np.zeros((20, 20), dtype=np.int64)
    pred[10:14, 10:14] = 2  # class 2 predicted, never in GT; class 1 in GT, never predicted
    out = _run(pred, target).compute()
    assert out["precision"][2] == 0 and torch.isnan(out["recall"][2]) and torch.isnan(out["bf1"][2])
    assert torch.isnan(out["precision"][1]) and out["recall"][1] == 0 and torch.isnan(out["bf1"][1])
    assert math.isnan(out["mbf1"].item())
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert math.isnan(BoundaryF1().compute()["mbf1"].item())


def test_input_validation() -> None:
    metric = BoundaryF1()
    ones = torch.ones(1, 4, 4, dtype=torch.long)
    with pytest.raises(ValueError, match="integer labels"):
        metric.update(ones.float(), ones, ones.bool())
    with pytest.raises(ValueError, match="bool mask"):
        metric.update(ones, ones, ones)
    with pytest.raises(ValueError, match=r"\(B, Hm, Wm\)"):
        metric.update(ones[0], ones[0], ones[0].bool())
    with pytest.raises(ValueError, match="exclude_labels"):
        BoundaryF1(exclude_labels=(13,))
